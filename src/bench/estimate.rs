//! `estimator_update_us`: one full estimator update (residual, η̂ by the exact ℓ1 solve, φ and
//! â) on the paper's octocopter, fed a noisy hover with a motor failing half-way so that the
//! active set changes during the run.

use nalgebra::{Matrix3, Matrix4xX, UnitQuaternion, Vector3};

use super::{time_us, Report};
use crate::estimate::{
    AttitudeSample, Estimator, EstimatorConfig, ImuSample, MotThrustCurve, MotorOutputs,
    MotorSample, Sample, VehicleParams, VelocitySample,
};
use crate::model::MAX_MOTORS;

/// The team's octocopter fixture (CONVENTIONS.md): plus-octa numbering, 30 N rotors.
fn octo() -> VehicleParams {
    let spec = [
        (0.0f64, 0.45, -1.0),
        (180.0, 0.45, -1.0),
        (45.0, 0.785, 1.0),
        (135.0, 0.785, 1.0),
        (-45.0, 0.785, 1.0),
        (-135.0, 0.785, 1.0),
        (-90.0, 0.45, -1.0),
        (90.0, 0.45, -1.0),
    ];
    let mut b0 = Matrix4xX::zeros(spec.len());
    for (i, (deg, r, dir)) in spec.iter().enumerate() {
        let (x, y) = (r * deg.to_radians().cos(), r * deg.to_radians().sin());
        b0[(0, i)] = 30.0;
        b0[(1, i)] = -y * 30.0;
        b0[(2, i)] = x * 30.0;
        b0[(3, i)] = dir * 0.016 * 30.0;
    }
    VehicleParams {
        b0,
        mass_kg: 9.4,
        inertia_kgm2: Matrix3::from_diagonal(&Vector3::new(0.75, 0.75, 1.35)),
        motor_time_constant_s: 0.04,
        thrust_curve: Box::new(MotThrustCurve::default()),
    }
}

pub fn run(report: &mut Report) {
    let mut est = match Estimator::new(octo(), EstimatorConfig::default()) {
        Ok(e) => e,
        Err(_) => return,
    };
    // Deterministic pseudo-noise (an LCG): the bench must not depend on a random crate.
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut noise = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let n = 20_000usize;
    // time_us warms up with n/10 extra calls; generate enough IMU samples for all of them.
    let total = n + n / 10 + 10;
    let mut samples = Vec::with_capacity(total * 2);
    for k in 0..total as u64 {
        let t_us = 1_000 + k * 2_500;
        let failed = k as usize > total / 2;
        if k % 4 == 0 {
            let mut u = [0.0; MAX_MOTORS];
            for (i, v) in u.iter_mut().enumerate().take(8) {
                *v = 0.384 + 0.02 * noise() + if failed && i != 2 { 0.05 } else { 0.0 };
            }
            samples.push(Sample::Motors(MotorSample {
                time_us: t_us,
                outputs: MotorOutputs::ThrustFraction(u),
            }));
            samples.push(Sample::Attitude(AttitudeSample {
                time_us: t_us,
                body_to_ned: UnitQuaternion::identity(),
            }));
            samples.push(Sample::Velocity(VelocitySample {
                time_us: t_us,
                velocity_ned_mps: Vector3::new(3.0, 0.0, 0.0),
            }));
        }
        let roll = if failed { 2.0 } else { 0.0 };
        samples.push(Sample::Imu(ImuSample {
            time_us: t_us,
            specific_force_mps2: Vector3::new(0.3 * noise(), 0.3 * noise(), -9.8 + 0.3 * noise()),
            gyro_rps: Vector3::new(
                roll * (k as f64 * 0.0025) % 1.0 + 0.01 * noise(),
                0.01 * noise(),
                0.01 * noise(),
            ),
        }));
    }
    // Held samples are pushed outside the timed region; each timed call is one IMU update.
    let mut it = samples.into_iter();
    let stats = time_us(n, || {
        for s in it.by_ref() {
            let imu = matches!(s, Sample::Imu(_));
            std::hint::black_box(est.update(&s));
            if imu {
                break;
            }
        }
    });
    report.insert_stats("estimator_update_us", stats);
}
