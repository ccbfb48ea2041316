//! `estimator_update_us`: one full estimator update (residual, η̂ by the exact ℓ1 solve, φ and
//! â) on the paper's octocopter, fed a noisy hover with a motor failing half-way so that the
//! active set changes during the run.

use nalgebra::{Matrix3, Matrix4xX, UnitQuaternion, Vector3};

use super::{time_us, Report};
use crate::estimate::basis::MlpBasis;
use crate::estimate::rotor_drag::RotorDrag;
use crate::estimate::safetensors::{Safetensors, Tensor};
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
    let mut positions = Vec::with_capacity(spec.len());
    for (i, (deg, r, dir)) in spec.iter().enumerate() {
        let (x, y) = (r * deg.to_radians().cos(), r * deg.to_radians().sin());
        positions.push(Vector3::new(x, y, 0.0));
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
        esc_rpm: Default::default(),
        // params/octocopter.toml's law: the update then pays for the drag columns.
        rotor_drag: RotorDrag::new(0.09, positions, 0.5 * 1.225 * 0.25),
    }
}

/// A φ shaped like the published Neural-Fly model (v_ned, q, 8 PWM → 50 → 60 → 50 → 2, h = 3),
/// with fixed pseudo-random weights: inference cost does not depend on what was learned.
fn daiml_shaped_phi() -> Option<MlpBasis> {
    let layers = [15usize, 50, 60, 50, 2];
    let mut st = Safetensors::default();
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    for k in 0..layers.len() - 1 {
        let (i, o) = (layers[k], layers[k + 1]);
        let mut draw = |n: usize| -> Vec<f64> {
            (0..n)
                .map(|_| {
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5) * 0.4
                })
                .collect()
        };
        st.tensors.insert(
            format!("phi.{k}.weight"),
            Tensor {
                shape: vec![o, i],
                data: draw(o * i),
            },
        );
        st.tensors.insert(
            format!("phi.{k}.bias"),
            Tensor {
                shape: vec![o],
                data: draw(o),
            },
        );
    }
    for (k, v) in [
        ("format", "nfft-phi-v1"),
        ("input_layout", "v_ned,q_wxyz,pwm_div_1000"),
        ("h", "3"),
        ("motor_count", "8"),
        ("output_frame", "ned"),
    ] {
        st.metadata.insert(k.into(), v.into());
    }
    MlpBasis::from_safetensors(&st, 8).ok()
}

pub fn run(report: &mut Report) {
    if let Ok(est) = Estimator::new(octo(), EstimatorConfig::default()) {
        report.insert_stats("estimator_update_us", time_updates(est));
    }
    // The same with a DAIML-shaped MLP for φ instead of the analytic drag basis.
    if let Some(phi) = daiml_shaped_phi() {
        if let Ok(est) = Estimator::with_basis(octo(), EstimatorConfig::default(), Box::new(phi)) {
            report.insert_stats("estimator_update_mlp_us", time_updates(est));
        }
    }
}

fn time_updates(mut est: Estimator) -> super::Stats {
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
    stats
}
