//! Residual measurement: what y is on known motion, PWM through the MOT_* curve, and how
//! missing, stale, non-finite and out-of-order inputs are reported and skipped.

#![allow(clippy::needless_range_loop)]

mod estimate_support;

use estimate_support::{b0, config, inertia, vehicle, Flight, Scenario, M, MASS_KG};
use nalgebra::{UnitQuaternion, Vector3, Vector4};
use nfft::estimate::residual::{Skip, Stream};
use nfft::estimate::{
    AttitudeSample, Estimator, ImuSample, MotorOutputs, MotorSample, Sample, Status, VelocitySample,
};
use nfft::model::MAX_MOTORS;

fn mean_residual(sc: Scenario, from_s: f64, to_s: f64) -> (Vector4<f64>, usize) {
    let mut est = Estimator::new(vehicle(), config()).unwrap();
    let mut sum = Vector4::zeros();
    let mut n = 0;
    for e in Flight::new(sc) {
        let r = est.update(&e.sample);
        if matches!(e.sample, Sample::Imu(_)) && e.t_s >= from_s && e.t_s < to_s {
            assert_eq!(r.status, Status::Updated, "at {}", e.t_s);
            sum += r.residual_wrench;
            n += 1;
        }
    }
    (sum / n as f64, n)
}

#[test]
fn nominal_hover_through_pwm_has_no_residual() {
    let mut sc = Scenario::hover(1);
    sc.pwm = true;
    sc.duration_s = 4.0;
    let (y, n) = mean_residual(sc, 1.0, 4.0);
    println!("mean residual over {n} updates (PWM path): {y:?}");
    // PWM is quantised to 1 µs (≈ 0.1 % thrust per motor): a few tenths of a newton.
    assert!(
        y[0].abs() < 0.5 && y.fixed_rows::<3>(1).norm() < 0.05,
        "{y:?}"
    );
}

#[test]
fn a_dead_motor_shows_as_its_b0_column() {
    let motor = 2;
    let mut sc = Scenario::hover(2).with_failure(2.0, motor, 0.0);
    sc.gust_mps = 0.0;
    let mut est = Estimator::new(vehicle(), config()).unwrap();
    let (mut y, mut u_i, mut n, mut nu) = (Vector4::zeros(), 0.0, 0, 0);
    let mut aero = Vector3::zeros();
    for e in Flight::new(sc) {
        let r = est.update(&e.sample);
        if e.t_s < 4.0 || e.t_s >= 6.0 {
            continue;
        }
        match e.sample {
            Sample::Imu(_) => {
                y += r.residual_wrench;
                aero += e.aero_body_n;
                n += 1;
            }
            Sample::Motors(MotorSample {
                outputs: MotorOutputs::ThrustFraction(u),
                ..
            }) => {
                u_i += u[motor];
                nu += 1;
            }
            _ => {}
        }
    }
    let y = y / n as f64;
    let u_i = u_i / nu as f64;
    let aero = aero / n as f64;
    // The dead rotor's share of the nominal wrench B0·u is what is missing, plus the true drag
    // along body z (the vehicle sinks while it settles), which the thrust row also sees.
    let mut expected = -b0().column(motor).into_owned() * u_i;
    expected[0] -= aero.z;
    println!(
        "motor {}: mean y {y:?}, expected {expected:?} with mean u {u_i:.3}, drag z {:.2} N",
        motor + 1,
        aero.z
    );
    assert!(
        (y - expected).norm() < 0.03 * expected.norm(),
        "y {y:?} expected {expected:?}"
    );
}

#[test]
fn angular_acceleration_comes_from_the_gyro() {
    // A constant angular acceleration about x with hover thrust: y's roll row is J·α.
    let mut est = Estimator::new(vehicle(), config()).unwrap();
    let alpha = Vector3::new(2.0, 0.0, 0.0);
    let hover = MASS_KG * 9.80665 / (M as f64 * 30.0);
    let mut u = [0.0; MAX_MOTORS];
    u[..M].fill(hover);
    let mut last = None;
    for k in 0..400u64 {
        let t_us = k * 2500;
        let t = t_us as f64 * 1e-6;
        est.update(&Sample::Motors(MotorSample {
            time_us: t_us,
            outputs: MotorOutputs::ThrustFraction(u),
        }));
        est.update(&Sample::Attitude(AttitudeSample {
            time_us: t_us,
            body_to_ned: UnitQuaternion::identity(),
        }));
        est.update(&Sample::Velocity(VelocitySample {
            time_us: t_us,
            velocity_ned_mps: Vector3::zeros(),
        }));
        let imu = ImuSample {
            time_us: t_us,
            specific_force_mps2: Vector3::new(0.0, 0.0, -9.80665),
            gyro_rps: alpha * t,
        };
        last = Some(est.update(&Sample::Imu(imu)));
    }
    let r = last.unwrap();
    let w = alpha * 0.9975;
    let expected = inertia() * alpha + w.cross(&(inertia() * w));
    println!(
        "roll residual {:.4} N·m, J·α + ω×Jω = {:.4}",
        r.residual_wrench[1], expected.x
    );
    assert!((r.residual_wrench[1] - expected.x).abs() < 1e-3 * expected.x.abs().max(1.0));
    assert!(r.residual_wrench[0].abs() < 0.05);
}

fn fixture() -> Estimator {
    Estimator::new(vehicle(), config()).unwrap()
}

fn imu(t_us: u64) -> Sample {
    Sample::Imu(ImuSample {
        time_us: t_us,
        specific_force_mps2: Vector3::new(0.0, 0.0, -9.80665),
        gyro_rps: Vector3::zeros(),
    })
}

fn feed_all(est: &mut Estimator, t_us: u64) {
    let mut u = [0.0; MAX_MOTORS];
    u[..M].fill(0.384);
    est.update(&Sample::Motors(MotorSample {
        time_us: t_us,
        outputs: MotorOutputs::ThrustFraction(u),
    }));
    est.update(&Sample::Attitude(AttitudeSample {
        time_us: t_us,
        body_to_ned: UnitQuaternion::identity(),
    }));
    est.update(&Sample::Velocity(VelocitySample {
        time_us: t_us,
        velocity_ned_mps: Vector3::zeros(),
    }));
}

#[test]
fn missing_and_stale_streams_are_reported_and_skipped() {
    let mut est = fixture();
    assert_eq!(
        est.update(&imu(1000)).status,
        Status::Skipped(Skip::Missing(Stream::Motors))
    );
    feed_all(&mut est, 2000);
    assert_eq!(est.update(&imu(3000)).status, Status::Skipped(Skip::Warmup));
    assert_eq!(est.update(&imu(5500)).status, Status::Updated);
    // Motors go silent: after 100 ms every update is skipped, and says why.
    let mut t = 5500;
    let mut stale = None;
    while t < 200_000 {
        t += 2500;
        if let Status::Skipped(s) = est.update(&imu(t)).status {
            stale = Some((t, s));
            break;
        }
    }
    let (t_stale, s) = stale.expect("stale motors were used");
    assert!(
        matches!(
            s,
            Skip::Stale {
                stream: Stream::Motors,
                limit_us: 100_000,
                ..
            }
        ),
        "{s:?}"
    );
    assert!(
        (100_000..=105_000).contains(&(t_stale - 2000)),
        "flagged after {} µs",
        t_stale - 2000
    );
    let before = est.counters();
    let r = est.update(&imu(t_stale + 2500));
    assert!(matches!(r.status, Status::Skipped(Skip::Stale { .. })));
    assert_eq!(est.counters().skipped, before.skipped + 1);
    assert_eq!(est.counters().updates, before.updates);
}

#[test]
fn bad_samples_are_refused_with_a_reason() {
    let mut est = fixture();
    feed_all(&mut est, 0);
    est.update(&imu(1000));
    est.update(&imu(3500));
    let good = *est.last();
    let nan = Sample::Imu(ImuSample {
        time_us: 6000,
        specific_force_mps2: Vector3::new(f64::NAN, 0.0, -9.8),
        gyro_rps: Vector3::zeros(),
    });
    let r = est.update(&nan);
    assert_eq!(r.status, Status::Skipped(Skip::NonFinite(Stream::Imu)));
    assert_eq!(r.eta, good.eta);
    let r = est.update(&imu(3500));
    assert!(matches!(
        r.status,
        Status::Skipped(Skip::NonMonotonicTime {
            stream: Stream::Imu,
            ..
        })
    ));
    let mut u = [0.0; MAX_MOTORS];
    u[0] = f64::INFINITY;
    let r = est.update(&Sample::Motors(MotorSample {
        time_us: 6000,
        outputs: MotorOutputs::ThrustFraction(u),
    }));
    assert_eq!(r.status, Status::Skipped(Skip::NonFinite(Stream::Motors)));
    // A gap in the IMU restarts the filters and says so.
    feed_all(&mut est, 100_000);
    let r = est.update(&imu(100_000));
    assert!(
        matches!(
            r.status,
            Status::Skipped(Skip::ImuGap { gap_us: 96_500, .. })
        ),
        "{:?}",
        r.status
    );
    assert_eq!(est.update(&imu(102_500)).status, Status::Updated);
}

#[test]
fn a_non_finite_estimate_is_reset_and_reported_never_passed_on() {
    let mut est = fixture();
    feed_all(&mut est, 0);
    est.update(&imu(1000));
    // An absurd but finite specific force: y stays finite, the least-squares sums overflow.
    let huge = Sample::Imu(ImuSample {
        time_us: 3500,
        specific_force_mps2: Vector3::new(0.0, 0.0, 1e308),
        gyro_rps: Vector3::zeros(),
    });
    let r = est.update(&huge);
    assert!(matches!(r.status, Status::Reset(_)), "{:?}", r.status);
    assert!(r.eta.iter().all(|v| v.is_finite() && *v == 1.0));
    assert!(r.residual_force_body_n.iter().all(|v| v.is_finite()));
    assert!(est.counters().resets >= 1);
    // And it carries on.
    feed_all(&mut est, 6000);
    let mut t = 6000;
    let mut ok = false;
    for _ in 0..10 {
        t += 2500;
        ok |= est.update(&imu(t)).status == Status::Updated;
    }
    assert!(ok);
}
