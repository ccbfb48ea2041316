//! `estimator_update_ambiguous_us`: one full estimator update while two or more motors are
//! suspected, the only case that runs the ambiguity test's extra solves (docs/estimator.md,
//! "Ambiguous failures"). The telemetry is the embedded vehicle's (params/octocopter.toml) in
//! hover with motors 3 and 6 failing together on the nominal mixer, at ArduPilot-like stream
//! rates, without rpm; the timed updates are the ones after the failure.
//! `estimator_ambiguity_tested_share` says how many of them ran the test.

use super::{time_us, Report};
use crate::estimate::{Estimator, EstimatorConfig, Sample, VehicleParams};
use crate::evaluate::feed::{TelemetryFeed, TelemetryRates};
use crate::model::{Vehicle, MAX_MOTORS};
use crate::run::pipeline::estimator_sample;
use crate::sim::{FailureEvent, FailureScript, ImuConfig, SimConfig, SimVehicle, SimVehicleConfig};

const OCTOCOPTER_TOML: &str = include_str!("../../params/octocopter.toml");
const FAIL_AT_S: f64 = 4.0;
const TIMED_UPDATES: usize = 1600;

pub fn run(report: &mut Report) {
    let Some((vehicle, before, after)) = telemetry() else {
        return;
    };
    // Without rpm: a dead motor's rpm proves it, and proven motors are never ambiguous.
    let mut cfg = EstimatorConfig::default();
    cfg.rpm.enabled = false;
    let Ok(mut est) = Estimator::new(VehicleParams::from_vehicle(&vehicle), cfg) else {
        return;
    };
    for s in &before {
        est.update(s);
    }
    let mut it = after.iter();
    let (mut imu_updates, mut tested) = (0usize, 0usize);
    let stats = time_us(TIMED_UPDATES, || {
        for s in it.by_ref() {
            let e = est.update(s);
            if matches!(s, Sample::Imu(_)) {
                imu_updates += 1;
                tested += usize::from(e.separation.is_finite());
                break;
            }
        }
    });
    report.insert_stats("estimator_update_ambiguous_us", stats);
    report.insert_number(
        "estimator_ambiguity_tested_share",
        tested as f64 / imu_updates.max(1) as f64,
    );
}

/// The samples before the failure, and enough after it for the timed updates, as the bridge
/// receives them (`evaluate::feed`, ArduCopter's stream rates) and hands them to the estimator.
fn telemetry() -> Option<(Vehicle, Vec<Sample>, Vec<Sample>)> {
    let vehicle = Vehicle::from_toml_str(
        OCTOCOPTER_TOML,
        std::path::Path::new("params/octocopter.toml"),
    )
    .ok()?;
    let mut sim = SimVehicle::new(
        vehicle.clone(),
        SimVehicleConfig {
            sim: SimConfig {
                seed: 11,
                imu: ImuConfig::typical(),
                failures: FailureScript::new(vec![
                    FailureEvent::complete(3, FAIL_AT_S, None),
                    FailureEvent::complete(6, FAIL_AT_S, None),
                ]),
                ..SimConfig::default()
            },
            ..SimVehicleConfig::default()
        },
    );
    let mut feed = TelemetryFeed::new(&TelemetryRates::default());
    let mut rpm = [f64::NAN; MAX_MOTORS];
    let (mut before, mut after) = (Vec::new(), Vec::new());
    let needed = TIMED_UPDATES + TIMED_UPDATES / 10 + 10;
    let (mut due, mut imu_after) = (Vec::new(), 0);
    while imu_after < needed {
        sim.step();
        due.clear();
        feed.due(&sim, &mut due);
        let failed = sim.time_s() >= FAIL_AT_S;
        for s in due.iter().filter_map(|s| estimator_sample(s, &mut rpm)) {
            if failed {
                imu_after += usize::from(matches!(s, Sample::Imu(_)));
                after.push(s);
            } else {
                before.push(s);
            }
        }
    }
    Some((vehicle, before, after))
}
