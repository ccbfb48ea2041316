//! One evaluation flight, in-process and in simulated time: the simulator (src/sim) flies a
//! route, its telemetry reaches the bridge's own `Pipeline` at ArduCopter-like rates
//! (`feed`), and what the pipeline sends reaches the vehicle as lua/nfft_mixer.lua applies it
//! (`mixer_script`). No MAVLink and no threads: one flight is a pure function of its spec,
//! the same every time for a seed.

use nalgebra::Vector3;

use super::controller::Controller;
use super::feed::{TelemetryFeed, TelemetryRates};
use super::mixer_script::{MixerScript, UplinkModel};
use super::EvaluateError;
use crate::demo::scenario::TruthRow;
use crate::estimate::config::EstimatorConfig;
use crate::estimate::detect::Innovation;
use crate::estimate::Status;
use crate::model::{FactorTable, Vehicle};
use crate::run::estimate_log::{AllocationEvent, EstimateLogRow, RowRecorder};
use crate::run::events::{EventKind, IdentificationEvent};
use crate::run::pipeline::{Pipeline, PipelineConfig};
use crate::sim::{
    FailureEvent, ImuConfig, SimConfig, SimVehicle, SimVehicleConfig, Trajectory, WindConfig,
};

/// Height every evaluation flight holds, m (the paper's 10 m).
pub const ALTITUDE_M: f64 = 10.0;

/// What the vehicle flies once it has settled in hover.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Route {
    Hover,
    /// Straight north at this ground speed.
    Straight {
        speed_mps: f64,
    },
    /// A guided trajectory from the hover point, e.g. the demo's lap
    /// (`demo::scenario::ScenarioConfig::trajectory`).
    Path(Trajectory),
}

impl Route {
    fn trajectory(self) -> Trajectory {
        let origin = Vector3::new(0.0, 0.0, -ALTITUDE_M);
        match self {
            Route::Hover => Trajectory::Hover {
                position_ned_m: origin,
                yaw_rad: 0.0,
            },
            Route::Straight { speed_mps } => Trajectory::Velocity {
                velocity_ned_mps: Vector3::new(speed_mps, 0.0, 0.0),
                yaw_rad: 0.0,
            },
            Route::Path(t) => t,
        }
    }

    /// Where the vehicle should be `t_s` after the route started.
    fn position_target(self, t_s: f64) -> Vector3<f64> {
        let origin = Vector3::new(0.0, 0.0, -ALTITUDE_M);
        match self {
            Route::Straight { speed_mps } => origin + Vector3::new(speed_mps * t_s, 0.0, 0.0),
            _ => self
                .trajectory()
                .command(t_s)
                .position_ned_m
                .unwrap_or(origin),
        }
    }
}

/// Everything a flight is flown with that is not the flight itself.
#[derive(Clone, Debug)]
pub struct EvalSetup {
    pub vehicle: Vehicle,
    pub estimator: EstimatorConfig,
    pub pipeline: PipelineConfig,
    pub rates: TelemetryRates,
    pub uplink: UplinkModel,
    /// Rate of the recorded truth, Hz.
    pub record_hz: f64,
}

const OCTOCOPTER_TOML: &str = include_str!("../../params/octocopter.toml");
const ESTIMATOR_TOML: &str = include_str!("../../params/estimator.toml");

impl EvalSetup {
    /// The shipped octocopter and estimator tuning (compiled in, so it runs from anywhere).
    pub fn shipped() -> Result<EvalSetup, EvaluateError> {
        let vehicle = Vehicle::from_toml_str(
            OCTOCOPTER_TOML,
            std::path::Path::new("params/octocopter.toml"),
        )?;
        let estimator = EstimatorConfig::parse(
            ESTIMATOR_TOML,
            std::path::Path::new("params/estimator.toml"),
        )?;
        Ok(EvalSetup::new(vehicle, estimator))
    }

    pub fn new(vehicle: Vehicle, estimator: EstimatorConfig) -> EvalSetup {
        EvalSetup {
            vehicle,
            estimator,
            pipeline: PipelineConfig::default(),
            rates: TelemetryRates::default(),
            uplink: UplinkModel::default(),
            record_hz: 50.0,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct FlightSpec {
    pub seed: u64,
    pub controller: Controller,
    pub route: Route,
    /// Hover before the route starts, s: the estimator starts from its prior at take-off.
    pub settle_s: f64,
    /// Route time flown, s.
    pub route_s: f64,
    /// Failures, times in seconds after the route started.
    pub failures: Vec<FailureEvent>,
    pub wind: WindConfig,
    /// Whether the ESCs report rpm (DShot telemetry). The paper's results have none.
    pub rpm: bool,
}

/// An identification event with the simulated time the pipeline reported it (confirmed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReportedEvent {
    pub reported_us: u64,
    pub event: IdentificationEvent,
}

#[derive(Clone, Debug)]
pub struct FlightRecord {
    pub spec: FlightSpec,
    /// Simulated µs at which the route started.
    pub route_start_us: u64,
    /// The vehicle's own mixer table, the one a revert restores.
    pub nominal_table: FactorTable,
    pub truth: Vec<TruthRow>,
    /// What the bridge believed at each recorded instant that it had an estimate (its
    /// estimate log's rows: η̂, φâ, the table the allocation produced); empty for Baseline.
    pub bridge: Vec<EstimateLogRow>,
    pub events: Vec<ReportedEvent>,
    /// Every mixer table loaded: simulated µs, whether it was the nominal one, the table.
    pub mixers_applied: Vec<(u64, bool, FactorTable)>,
    /// Confirmed failures the allocation could not fly (run/uncontrollable.rs), as the bridge
    /// would act on them; the in-process flight records them and flies on.
    pub uncontrollable: Vec<crate::run::uncontrollable::Uncontrollable>,
    /// Every flying estimator update's (µs, s since the one before, innovation): the
    /// detection stage's input (evaluate/detection.rs).
    pub innovations: Vec<(u64, f64, Innovation)>,
}

impl FlightRecord {
    /// Simulated µs of a route-relative time.
    pub fn at_us(&self, route_t_s: f64) -> u64 {
        self.route_start_us + (route_t_s.max(0.0) * 1e6).round() as u64
    }

    /// The failure events, as (onset µs, end µs, 1-based motor).
    pub fn failure_windows(&self) -> Vec<(u64, u64, usize)> {
        let end = self.at_us(self.spec.route_s);
        self.spec
            .failures
            .iter()
            .map(|f| {
                (
                    self.at_us(f.start_s),
                    f.end_s.map_or(end, |e| self.at_us(e)),
                    usize::from(f.motor),
                )
            })
            .collect()
    }

    /// First confirmed identification of `motor` reported in [from_us, to_us).
    pub fn identified_at(&self, motor: usize, from_us: u64, to_us: u64) -> Option<u64> {
        self.events
            .iter()
            .find(|e| {
                e.event.kind == EventKind::Identified
                    && e.event.motor == motor
                    && e.reported_us >= from_us
                    && e.reported_us < to_us
            })
            .map(|e| e.reported_us)
    }

    /// Identifications of a motor that was healthy when it was reported, oldest first.
    pub fn false_identifications(&self) -> Vec<ReportedEvent> {
        let windows = self.failure_windows();
        self.events
            .iter()
            .filter(|e| e.event.kind == EventKind::Identified)
            .filter(|e| {
                !windows.iter().any(|&(on, off, m)| {
                    m == e.event.motor && e.reported_us >= on && e.reported_us < off
                })
            })
            .copied()
            .collect()
    }
}

fn sim_config(spec: &FlightSpec, route_start_s: f64) -> SimVehicleConfig {
    let mut sim = SimConfig {
        seed: spec.seed,
        wind: spec.wind,
        imu: ImuConfig::typical(),
        esc_rpm_per_command: if spec.rpm { 15_000.0 } else { 0.0 },
        ..SimConfig::default()
    };
    for f in &spec.failures {
        let mut f = *f;
        f.start_s += route_start_s;
        f.end_s = f.end_s.map(|e| e + route_start_s);
        sim.failures.push(f);
    }
    SimVehicleConfig {
        sim,
        start_position_ned_m: Vector3::new(0.0, 0.0, -ALTITUDE_M),
        ..SimVehicleConfig::default()
    }
}

/// Flies `spec` and records it. Deterministic: the same spec gives the same record.
pub fn fly(setup: &EvalSetup, spec: &FlightSpec) -> Result<FlightRecord, EvaluateError> {
    let c = spec.controller;
    let mut sim = SimVehicle::new(setup.vehicle.clone(), sim_config(spec, spec.settle_s));
    let mut pipeline = if c.runs_pipeline() {
        let cfg = PipelineConfig {
            allocation: c.allocation(),
            // A published figure: no solve may be cut short by how busy the machine is.
            solve_budget: None,
            ..setup.pipeline
        };
        Some(Pipeline::new(
            &setup.vehicle,
            c.estimator_config(&setup.estimator),
            cfg,
        )?)
    } else {
        None
    };
    let nominal = *sim.fc().mixer.factors();
    let mut script = MixerScript::new(&setup.uplink, nominal);
    let mut feed = TelemetryFeed::new(&setup.rates);
    let trajectory = spec.route.trajectory();
    let m = setup.vehicle.motor_count();

    let route_start_us = (spec.settle_s * 1e6).round() as u64;
    let end_us = route_start_us + (spec.route_s * 1e6).round() as u64;
    let record_us = (1e6 / setup.record_hz.max(1.0)).round() as u64;
    let rows = ((spec.settle_s + spec.route_s) * setup.record_hz) as usize + 2;
    let mut rec = FlightRecord {
        spec: spec.clone(),
        route_start_us,
        nominal_table: nominal,
        truth: Vec::with_capacity(rows),
        bridge: Vec::with_capacity(rows),
        events: Vec::new(),
        mixers_applied: Vec::new(),
        uncontrollable: Vec::new(),
        innovations: Vec::new(),
    };
    let mut samples = Vec::with_capacity(16);
    let mut new_events = Vec::new();
    let mut on_route = false;
    let mut next_record_us = 0;
    let mut recorder = RowRecorder::starting_with(nominal);
    let mut last: Option<EstimateLogRow> = None;
    // `last` has been pushed to the record.
    let mut recorded = true;
    while sim.time_us() < end_us {
        if !on_route && sim.time_us() >= route_start_us {
            sim.set_trajectory(trajectory);
            on_route = true;
        }
        script.step(&mut sim);
        sim.step();
        let now = sim.time_us();
        if let Some(p) = pipeline.as_mut() {
            if c == Controller::Omniscient {
                p.set_known_effectiveness(Some(&sim.truth().eta[..m]));
            }
            samples.clear();
            feed.due(&sim, &mut samples);
            for s in &samples {
                let Some(est) = p.push(s) else { continue };
                if !p.flying() {
                    last = Some(recorder.row(&est, false, f64::NAN, None));
                    continue;
                }
                if est.status == Status::Updated {
                    let dt = rec
                        .innovations
                        .last()
                        .map_or(0.0, |u| est.time_us.saturating_sub(u.0) as f64 * 1e-6);
                    rec.innovations.push((est.time_us, dt, est.innovation));
                }
                p.take_events(&mut new_events);
                rec.events
                    .extend(new_events.drain(..).map(|event| ReportedEvent {
                        reported_us: now,
                        event,
                    }));
                let cmd = p.allocate(&est);
                rec.uncontrollable.extend(p.uncontrollable(&est));
                if let Some(cmd) = &cmd {
                    if c.applies_mixer() {
                        script.send_table(now, &cmd.table, cmd.nominal);
                    }
                }
                let allocation = cmd.as_ref().map(|c| (c, f64::NAN));
                let mut row = recorder.row(&est, true, f64::NAN, allocation);
                // The record keeps one estimate per tick: an allocation made at an estimate it
                // drops is shown on the next one it keeps, or it would be lost from the log.
                if let Some(prev) =
                    last.filter(|r| !recorded && r.allocation != AllocationEvent::None)
                {
                    if row.allocation == AllocationEvent::None {
                        row.allocation = prev.allocation;
                        row.allocation_us = prev.allocation_us;
                    }
                }
                recorded = false;
                last = Some(row);
                if let Some(a) = p.feedforward_ned_mps2(&est) {
                    script.send_feedforward(now, a);
                }
            }
        }
        if now >= next_record_us {
            next_record_us = now + record_us;
            let route_t = on_route.then(|| (now - route_start_us) as f64 * 1e-6);
            let target = route_t.map_or(Vector3::new(0.0, 0.0, -ALTITUDE_M), |t| {
                spec.route.position_target(t)
            });
            let failing = sim.truth().eta[..m].iter().any(|&e| e < 1.0);
            rec.truth
                .push(TruthRow::of(&sim, on_route, failing, target));
            rec.bridge.extend(last);
            recorded = true;
        }
    }
    rec.mixers_applied = script.applied;
    Ok(rec)
}
