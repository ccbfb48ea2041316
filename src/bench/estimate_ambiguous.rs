//! `estimator_update_ambiguous_us`: one full estimator update while two or more motors are
//! suspected, the only case that runs the ambiguity test's extra solves (docs/estimator.md,
//! "Ambiguous failures"). The telemetry is the embedded vehicle's (params/octocopter.toml) in
//! hover with motors 3 and 6 failing together on the nominal mixer, at ArduPilot-like stream
//! rates; the timed updates are the ones after the failure. `estimator_ambiguity_tested_share`
//! says how many of them ran the test.

use super::{time_us, Report};
use crate::estimate::{
    AttitudeSample, Estimator, EstimatorConfig, ImuSample, MotorOutputs, MotorSample, Sample,
    VehicleParams, VelocitySample,
};
use crate::model::{Vehicle, MAX_MOTORS};
use crate::sim::{FailureEvent, FailureScript, ImuConfig, SimConfig, SimVehicle, SimVehicleConfig};

const OCTOCOPTER_TOML: &str = include_str!("../../params/octocopter.toml");
const FAIL_AT_S: f64 = 4.0;
const TIMED_UPDATES: usize = 1600;

pub fn run(report: &mut Report) {
    let Some((vehicle, before, after)) = telemetry() else {
        return;
    };
    let Ok(mut est) = Estimator::new(
        VehicleParams::from_vehicle(&vehicle),
        EstimatorConfig::default(),
    ) else {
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

/// The samples before the failure, and enough after it for the timed updates.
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
    let m = vehicle.motor_count();
    let dt_us = (sim.dt_s() * 1e6).round() as u64;
    let (mut before, mut after) = (Vec::new(), Vec::new());
    let needed = TIMED_UPDATES + TIMED_UPDATES / 10 + 10;
    let mut imu_after = 0;
    let mut k = 0u64;
    while imu_after < needed {
        sim.step();
        let tel = sim.telemetry();
        let t = tel.time_us;
        let out = if (t as f64) * 1e-6 < FAIL_AT_S {
            &mut before
        } else {
            &mut after
        };
        let every = |hz: u64| (k * dt_us) % (1_000_000 / hz) < dt_us;
        if every(100) {
            let mut pwm = [0u16; MAX_MOTORS];
            for i in 0..m {
                pwm[i] = tel.pwm_us[i].round() as u16;
            }
            out.push(Sample::Motors(MotorSample {
                time_us: t,
                outputs: MotorOutputs::PwmUs(pwm),
            }));
            out.push(Sample::Attitude(AttitudeSample {
                time_us: t,
                body_to_ned: tel.attitude,
            }));
        }
        if every(50) {
            out.push(Sample::Velocity(VelocitySample {
                time_us: t,
                velocity_ned_mps: tel.velocity_ned_mps,
            }));
        }
        if every(400) {
            out.push(Sample::Imu(ImuSample {
                time_us: t,
                specific_force_mps2: tel.specific_force_body_mps2,
                gyro_rps: tel.gyro_body_radps,
            }));
            if (t as f64) * 1e-6 >= FAIL_AT_S {
                imu_after += 1;
            }
        }
        k += 1;
    }
    Some((vehicle, before, after))
}
