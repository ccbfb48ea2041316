//! The real-SITL failure scenarios (tests/sitl_failures.rs) flown on the embedded vehicle:
//! the same vehicle (params/sitl-octa.toml, SITL's octa model), the same regimes, speeds and
//! failure timing, no rpm, calm air, through the bridge's own pipeline in process
//! (`evaluate::flight`). The measures are the SITL harness's (tests/sitl_support/metrics.rs):
//! tilt from the body axis of the second before onset, the largest heading error, the largest
//! distance from the path, over [onset, clear].
#![allow(dead_code)]

use nalgebra::Vector3;
use nfft::estimate::config::EstimatorConfig;
use nfft::evaluate::controller::Controller;
use nfft::evaluate::flight::{fly, EvalSetup, FlightRecord, FlightSpec, Route};
use nfft::model::Vehicle;
use nfft::run::events::EventKind;
use nfft::sim::{FailureEvent, WindConfig};

/// tests/sitl_support/flight.rs: FORWARD_MPS, and the hold / run-up before each failure.
pub const FORWARD_MPS: f64 = 6.0;
const HOVER_LEAD_S: f64 = 5.0;
const FORWARD_LEAD_S: f64 = 9.0;
/// tests/sitl_failures.rs: FAIL_S and RECOVER_S.
pub const FAIL_S: f64 = 4.0;
pub const RECOVER_S: f64 = 5.0;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Regime {
    Hover,
    Forward,
}

#[derive(Clone, Copy, Debug, Default)]
pub struct Figures {
    /// From onset to the bridge's confirmed identification (when it acts and reports).
    pub isolation_s: Option<f64>,
    /// From onset to the start of the crossing that identification confirmed (what `nfft run`
    /// prints as the event's time).
    pub crossing_s: Option<f64>,
    /// When the first failure table reached the vehicle's mixer, from onset.
    pub mixer_s: Option<f64>,
    pub tilt_deg: f64,
    pub yaw_deg: f64,
    pub cross_track_m: f64,
    pub altitude_m: f64,
}

fn setup() -> EvalSetup {
    let root = env!("CARGO_MANIFEST_DIR");
    let vehicle = Vehicle::load(format!("{root}/params/sitl-octa.toml")).unwrap();
    let estimator = EstimatorConfig::load(std::path::Path::new(&format!(
        "{root}/params/estimator.toml"
    )))
    .unwrap();
    let mut setup = EvalSetup::new(vehicle, estimator);
    // As `nfft run` flies it (the feed-forward washout among it); evaluate::flight still
    // solves without a wall-clock budget.
    setup.pipeline = setup.pipeline.in_flight();
    setup
}

/// One failure of `motor` in `regime`, flown with `controller` (Nfft or Baseline).
pub fn fly_failure(motor: u8, regime: Regime, controller: Controller, seed: u64) -> Figures {
    let (route, lead) = match regime {
        Regime::Hover => (Route::Hover, HOVER_LEAD_S),
        Regime::Forward => (
            Route::Straight {
                speed_mps: FORWARD_MPS,
            },
            FORWARD_LEAD_S,
        ),
    };
    let spec = FlightSpec {
        seed,
        controller,
        route,
        settle_s: 5.0,
        route_s: lead + FAIL_S + RECOVER_S,
        failures: vec![FailureEvent::complete(motor, lead, Some(lead + FAIL_S))],
        wind: WindConfig::default(),
        rpm: false,
    };
    let record = fly(&setup(), &spec).unwrap();
    figures(&record, usize::from(motor), regime)
}

fn body_z(q: &nalgebra::UnitQuaternion<f64>) -> Vector3<f64> {
    q * Vector3::z()
}

fn figures(r: &FlightRecord, motor: usize, regime: Regime) -> Figures {
    let (onset, clear, _) = r.failure_windows()[0];
    let before: Vec<Vector3<f64>> = r
        .truth
        .iter()
        .filter(|t| t.time_us + 1_000_000 >= onset && t.time_us < onset)
        .map(|t| body_z(&t.attitude))
        .collect();
    assert!(!before.is_empty(), "no truth before the onset");
    let reference = before.iter().sum::<Vector3<f64>>() / before.len() as f64;
    let mut f = Figures {
        isolation_s: r
            .identified_at(motor, onset, clear)
            .map(|t| (t - onset) as f64 * 1e-6),
        crossing_s: r
            .events
            .iter()
            .find(|e| {
                e.event.kind == EventKind::Identified
                    && e.event.motor == motor
                    && e.reported_us >= onset
                    && e.reported_us < clear
            })
            .map(|e| {
                let held_us = (e.event.confirmed_ms - e.event.time_boot_ms) * 1000;
                (e.reported_us - held_us).saturating_sub(onset) as f64 * 1e-6
            }),
        mixer_s: r
            .mixers_applied
            .iter()
            .find(|(t, nominal, _)| !nominal && *t >= onset && *t < clear)
            .map(|(t, _, _)| (t - onset) as f64 * 1e-6),
        ..Figures::default()
    };
    for t in r
        .truth
        .iter()
        .filter(|t| t.time_us >= onset && t.time_us <= clear)
    {
        f.tilt_deg = f
            .tilt_deg
            .max(body_z(&t.attitude).angle(&reference).to_degrees());
        // Every route here is flown heading north (yaw 0).
        let (_, _, yaw) = t.attitude.euler_angles();
        f.yaw_deg = f.yaw_deg.max(yaw.abs().to_degrees());
        let d = t.position_ned_m - t.position_target_ned_m;
        f.cross_track_m = f.cross_track_m.max(match regime {
            Regime::Hover => d.x.hypot(d.y),
            Regime::Forward => d.y.abs(),
        });
        f.altitude_m = f.altitude_m.max(d.z.abs());
    }
    f
}
