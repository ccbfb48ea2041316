//! The paper's scenario (§IV-B): the demo's 90 × 30 m rectangle at 7.5 m/s, two laps, four
//! 5-s failures of one motor, one on each long leg, flown once with an inboard and once with
//! an outboard motor failing, by each controller, in the same wind.

use nalgebra::Vector3;

use super::controller::Controller;
use super::flight::{FlightRecord, FlightSpec, Route, ALTITUDE_M};
use super::metrics::{
    event_metrics, mean_error_curves, mean_position_error_m, yaw_recovery_s, yaw_settled_s,
    EventMetrics, MaxMean, PeakTableRow,
};
use crate::demo::figures::true_force;
use crate::demo::scenario::ScenarioConfig;
use crate::run::estimate_log::EstimateLogRow;
use crate::sim::trajectory::rounded_rectangle_perimeter;
use crate::sim::{FailureEvent, WindConfig};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureSet {
    Inboard,
    Outboard,
}

impl FailureSet {
    pub const ALL: [FailureSet; 2] = [FailureSet::Inboard, FailureSet::Outboard];

    pub fn key(self) -> &'static str {
        match self {
            FailureSet::Inboard => "inboard",
            FailureSet::Outboard => "outboard",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct PaperScenario {
    /// The lap `nfft demo` flies (90 × 30 m at 7.5 m/s, corners rounded, speed ramped), and
    /// its first failure's onset and duration.
    pub lap: ScenarioConfig,
    pub laps: usize,
    /// ArduPilot motor numbers. The paper fails the rear-left outboard motor (6 on the
    /// shipped octocopter) and does not say which inboard one: 2 (rear) is assumed.
    pub inboard_motor: usize,
    pub outboard_motor: usize,
    pub settle_s: f64,
    pub seed: u64,
    pub wind: WindConfig,
}

impl Default for PaperScenario {
    fn default() -> Self {
        let lap = ScenarioConfig::default();
        PaperScenario {
            outboard_motor: lap.failed_motor,
            lap,
            laps: 2,
            inboard_motor: 2,
            settle_s: 3.0,
            seed: 1,
            // An outdoor day: a steady 2 m/s from the west-south-west and 0.5 m/s gusts.
            wind: WindConfig {
                steady_ned_mps: Vector3::new(0.8, 1.8, 0.0),
                turbulence_std_mps: 0.5,
                turbulence_tau_s: 2.0,
            },
        }
    }
}

impl PaperScenario {
    /// Route time of the whole flight: the ramp, then `laps` laps at speed.
    pub fn route_s(&self) -> f64 {
        let l = &self.lap;
        l.ramp_s + self.laps as f64 * (l.lap_s() - l.ramp_s)
    }

    /// Failure onsets, route seconds: one on each long leg (north and south, every lap), at
    /// the point along the leg where the demo's failure starts on the first north leg.
    pub fn onsets_s(&self) -> Vec<f64> {
        let l = &self.lap;
        let v = l.speed_mps.max(0.1);
        // Arc length flown by route time t once the ramp is over (Trajectory::RoundedRectangle).
        let arc_at = |t: f64| v * (t - 0.5 * l.ramp_s);
        let time_at = |s: f64| s / v + 0.5 * l.ramp_s;
        // The lap's geometry as Trajectory::RoundedRectangle clamps it: straight north leg,
        // then a quarter arc, the east leg, a quarter arc, then the south leg.
        let r = l
            .corner_radius_m
            .min(0.5 * l.north_m.abs())
            .min(0.5 * l.east_m.abs())
            .max(1e-3);
        let (long_m, short_m) = (l.north_m.abs() - 2.0 * r, l.east_m.abs() - 2.0 * r);
        let quarter_m = 0.5 * std::f64::consts::PI * r;
        let perimeter = rounded_rectangle_perimeter(l.north_m, l.east_m, l.corner_radius_m);
        let into_leg_m = arc_at(l.failure_at_s.max(l.ramp_s));
        (0..self.laps)
            .flat_map(|lap| {
                let north = lap as f64 * perimeter;
                [north, north + long_m + 2.0 * quarter_m + short_m]
            })
            .map(|leg_start| time_at(leg_start + into_leg_m))
            .collect()
    }

    pub fn motor(&self, set: FailureSet) -> usize {
        match set {
            FailureSet::Inboard => self.inboard_motor,
            FailureSet::Outboard => self.outboard_motor,
        }
    }

    pub fn spec(&self, set: FailureSet, controller: Controller) -> FlightSpec {
        let motor = self.motor(set) as u8;
        let mut lap = self.lap;
        lap.altitude_m = ALTITUDE_M;
        let d = self.lap.failure_duration_s;
        FlightSpec {
            seed: self.seed,
            controller,
            route: Route::Path(lap.trajectory()),
            settle_s: self.settle_s,
            route_s: self.route_s(),
            failures: self
                .onsets_s()
                .into_iter()
                .map(|t| FailureEvent::complete(motor, t, Some(t + d)))
                .collect(),
            wind: self.wind,
            rpm: false,
        }
    }

    /// Every flight of the scenario, in the order `PaperResults::from_records` expects.
    pub fn specs(&self, controllers: &[Controller]) -> Vec<FlightSpec> {
        FailureSet::ALL
            .iter()
            .flat_map(|&set| controllers.iter().map(move |&c| (set, c)))
            .map(|(set, c)| self.spec(set, c))
            .collect()
    }

    pub fn failure_set_of(&self, spec: &FlightSpec) -> Option<FailureSet> {
        let motor = usize::from(spec.failures.first()?.motor);
        FailureSet::ALL
            .into_iter()
            .find(|&s| self.motor(s) == motor)
    }
}

/// One controller's flight of one failure set, summarised.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerResult {
    pub set: FailureSet,
    pub controller: Controller,
    pub events: Vec<EventMetrics>,
    pub table: PeakTableRow,
    pub mean_position_error_m: f64,
    /// Over the events: onset to confirmed identification, s (NaN: none identified).
    pub isolation_s: MaxMean,
    pub events_isolated: usize,
    /// Fig. 6: the mean error curves and when the mean yaw error is back within 0.5°.
    pub curves: Vec<(f64, [f64; 3])>,
    pub yaw_recovery_s: Option<f64>,
    /// When the mean yaw error is within 0.5° for the rest of the event.
    pub yaw_settled_s: Option<f64>,
    /// Position error over the route (Fig. 7): (route s, north, east, down error m).
    pub position_error: Vec<(f64, [f64; 3])>,
    /// Fig. 5: the bridge's estimate-log rows (vehicle time) and the simulator's true
    /// residual force (vehicle s, NED N).
    pub estimates: Vec<EstimateLogRow>,
    pub true_force_ned_n: Vec<(f64, [f64; 3])>,
    /// When a mixer table was loaded (route s, nominal?).
    pub mixers_applied: Vec<(f64, bool)>,
}

impl ControllerResult {
    pub fn of(set: FailureSet, rec: &FlightRecord) -> ControllerResult {
        let events = event_metrics(rec);
        let iso: Vec<f64> = events.iter().filter_map(|e| e.isolation_s).collect();
        let curves = mean_error_curves(rec);
        let route_s = |t_us: u64| (t_us as f64 - rec.route_start_us as f64) * 1e-6;
        ControllerResult {
            set,
            controller: rec.spec.controller,
            table: PeakTableRow::of(&events),
            mean_position_error_m: mean_position_error_m(rec),
            isolation_s: MaxMean::of(iso.iter().copied()),
            events_isolated: iso.len(),
            yaw_recovery_s: yaw_recovery_s(&curves),
            yaw_settled_s: yaw_settled_s(&curves),
            curves,
            events,
            position_error: rec
                .truth
                .iter()
                .filter(|r| r.phase_rectangle)
                .map(|r| {
                    let e = r.position_ned_m - r.position_target_ned_m;
                    (route_s(r.time_us), [e.x, e.y, e.z])
                })
                .collect(),
            estimates: rec.bridge.clone(),
            true_force_ned_n: true_force(&rec.truth),
            mixers_applied: rec
                .mixers_applied
                .iter()
                .map(|&(t, n, _)| (route_s(t), n))
                .collect(),
        }
    }
}

/// Table I, Fig. 6 and Fig. 7 of the paper: every controller under both failure sets.
#[derive(Clone, Debug, PartialEq)]
pub struct PaperResults {
    pub scenario: PaperScenario,
    pub results: Vec<ControllerResult>,
}

impl PaperResults {
    pub fn get(&self, set: FailureSet, c: Controller) -> Option<&ControllerResult> {
        self.results
            .iter()
            .find(|r| r.set == set && r.controller == c)
    }
}

/// Table I as the paper printed it, degrees: (roll, pitch, yaw) × (max, mean).
pub fn paper_table1(set: FailureSet, c: Controller) -> Option<[[f64; 2]; 3]> {
    use Controller::*;
    use FailureSet::*;
    Some(match (set, c) {
        (Inboard, Baseline) => [[4.75, 4.38], [8.05, 7.79], [8.55, 5.97]],
        (Inboard, NeuralFly) => [[4.66, 4.37], [7.80, 7.24], [7.77, 6.63]],
        (Inboard, Nfft) => [[4.07, 3.98], [6.89, 6.43], [5.45, 5.24]],
        (Inboard, Omniscient) => [[2.46, 2.01], [3.18, 2.74], [2.01, 1.69]],
        (Outboard, Baseline) => [[8.53, 8.37], [9.64, 8.13], [14.95, 12.88]],
        (Outboard, NeuralFly) => [[10.42, 9.92], [10.98, 9.51], [21.13, 15.69]],
        (Outboard, Nfft) => [[8.22, 7.45], [8.73, 7.38], [7.75, 6.99]],
        (Outboard, Omniscient) => [[4.22, 3.57], [3.80, 3.36], [2.32, 1.91]],
        (_, Px4Style) => return None,
    })
}

/// Fig. 7(b) as the paper states it: mean position error relative to the baseline's
/// (Neural-Fly +74 %, NFFT −48 %); the paper gives no absolute figures.
pub fn paper_position_error_ratio(c: Controller) -> Option<f64> {
    match c {
        Controller::Baseline => Some(1.0),
        Controller::NeuralFly => Some(1.74),
        Controller::Nfft => Some(0.52),
        _ => None,
    }
}

/// NFFT's time to yaw within 0.5° after an outboard failure (§IV-B); the baseline and
/// Neural-Fly never recovered.
pub const PAPER_NFFT_YAW_RECOVERY_S: f64 = 1.86;
