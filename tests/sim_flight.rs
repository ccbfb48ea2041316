//! Closed-loop flight of the embedded vehicle: equilibrium hover, step responses, motor failure
//! under the nominal and a failure-aware mixer, ArduCopter's thrust-boost condition, and
//! bit-identical determinism for a seed.

use nalgebra::{DMatrix, UnitQuaternion, Vector3};
use nfft::model::{FactorTable, MotorFactors, Vehicle};
use nfft::sim::fc::GuidedCommand;
use nfft::sim::{
    FailureEvent, FailureKind, ImuConfig, SimConfig, SimVehicle, SimVehicleConfig, Trajectory,
    WindConfig,
};

const VEHICLES: [&str; 4] = ["octocopter", "sitl-octa", "quad-x", "hexa-x"];

fn load(name: &str) -> Vehicle {
    Vehicle::load(format!("{}/params/{name}.toml", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

fn tilt_deg(q: &UnitQuaternion<f64>) -> f64 {
    let (r, p, _) = q.euler_angles();
    (r.cos() * p.cos()).clamp(-1.0, 1.0).acos().to_degrees()
}

fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    q.euler_angles().2
}

fn wrap_deg(a: f64) -> f64 {
    (a.to_degrees() + 180.0).rem_euclid(360.0) - 180.0
}

#[test]
fn every_vehicle_holds_hover_at_equilibrium() {
    for name in VEHICLES {
        let v = load(name);
        let chain = *v.output_chain();
        let hover_pwm = chain.thrust_fraction_to_pwm(v.hover_thrust_fraction());
        let mut sv = SimVehicle::new(v, SimVehicleConfig::default());
        let mut worst_tilt: f64 = 0.0;
        let mut worst_pos: f64 = 0.0;
        for _ in 0..100 {
            sv.run_for(0.1);
            let t = sv.telemetry();
            worst_tilt = worst_tilt.max(tilt_deg(&t.attitude));
            worst_pos = worst_pos.max((t.position_ned_m - Vector3::new(0.0, 0.0, -10.0)).norm());
        }
        let t = sv.telemetry();
        println!("{name}: 10 s hover, worst tilt {worst_tilt:.2e}°, worst position error {worst_pos:.2e} m, PWM {:.2} (hover from the model {hover_pwm:.2})", t.pwm_us[0]);
        assert!(worst_tilt < 0.01, "{name}: tilt {worst_tilt}");
        assert!(worst_pos < 0.01, "{name}: position error {worst_pos}");
        assert!(t.velocity_ned_mps.norm() < 1e-3, "{name}");
        for i in 0..t.motor_count {
            assert!(
                (t.pwm_us[i] - hover_pwm).abs() < 1.0,
                "{name}: motor {} at {} µs, hover {hover_pwm}",
                i + 1,
                t.pwm_us[i]
            );
        }
    }
}

/// Largest overshoot past the target and the time after which the error stays within `band`.
fn step_response(
    sv: &mut SimVehicle,
    seconds: f64,
    mut err: impl FnMut(&SimVehicle) -> f64,
    band: f64,
) -> (f64, f64) {
    let e0 = err(sv).abs();
    let mut overshoot: f64 = 0.0;
    let mut settled_at = 0.0;
    let t0 = sv.time_s();
    let n = (seconds / 0.01) as usize;
    for _ in 0..n {
        sv.run_for(0.01);
        let e = err(sv);
        // The error starts positive; overshoot is how far it goes negative.
        overshoot = overshoot.max(-e);
        if e.abs() > band {
            settled_at = sv.time_s() - t0;
        }
    }
    assert!(e0 > band);
    (overshoot, settled_at)
}

#[test]
fn step_responses_settle() {
    for name in ["sitl-octa", "octocopter", "quad-x", "hexa-x"] {
        // 2 m north.
        let mut sv = SimVehicle::new(load(name), SimVehicleConfig::default());
        sv.run_for(1.0);
        sv.set_guided(GuidedCommand {
            position_ned_m: Some(Vector3::new(2.0, 0.0, -10.0)),
            yaw_rad: Some(0.0),
            ..Default::default()
        });
        let (os_n, ts_n) = step_response(
            &mut sv,
            12.0,
            |s| 2.0 - s.telemetry().position_ned_m.x,
            0.05,
        );
        // 2 m up.
        let mut sv = SimVehicle::new(load(name), SimVehicleConfig::default());
        sv.run_for(1.0);
        sv.set_guided(GuidedCommand {
            position_ned_m: Some(Vector3::new(0.0, 0.0, -12.0)),
            yaw_rad: Some(0.0),
            ..Default::default()
        });
        let (os_z, ts_z) = step_response(
            &mut sv,
            12.0,
            |s| s.telemetry().position_ned_m.z + 12.0,
            0.05,
        );
        // 45° yaw.
        let mut sv = SimVehicle::new(load(name), SimVehicleConfig::default());
        sv.run_for(1.0);
        let target = 45f64.to_radians();
        sv.set_guided(GuidedCommand {
            position_ned_m: Some(Vector3::new(0.0, 0.0, -10.0)),
            yaw_rad: Some(target),
            ..Default::default()
        });
        let (os_y, ts_y) = step_response(
            &mut sv,
            12.0,
            |s| wrap_deg(target - yaw_of(&s.telemetry().attitude)),
            1.0,
        );
        println!("{name}: north 2 m: overshoot {os_n:.3} m, settled (5 cm) {ts_n:.2} s; up 2 m: overshoot {os_z:.3} m, settled {ts_z:.2} s; yaw 45°: overshoot {os_y:.2}°, settled (1°) {ts_y:.2} s");
        assert!(ts_n < 8.0 && os_n < 0.3, "{name} north");
        assert!(ts_z < 8.0 && os_z < 0.3, "{name} up");
        assert!(ts_y < 8.0 && os_y < 0.4 * 45.0, "{name} yaw");
    }
}

/// A factor table that knows the failure: the pseudo-inverse of B0·diag(η), scaled so each axis
/// keeps the nominal table's gain (B·F = diag of B0·F_nominal).
fn failure_aware_factors(v: &Vehicle, eta: &[f64]) -> FactorTable {
    let b0 = v.b0();
    let m = v.motor_count();
    let nominal = v.nominal_factors();
    let f_nom = DMatrix::from_fn(m, 4, |i, j| {
        let r = nominal.rows()[i];
        [r.throttle, r.roll, r.pitch, r.yaw][j] as f64
    });
    let b0d = DMatrix::from_fn(4, m, |r, c| b0[(r, c)]);
    let k = &b0d * &f_nom;
    let b = DMatrix::from_fn(4, m, |r, c| b0[(r, c)] * eta[c]);
    let a = b.pseudo_inverse(1e-9).unwrap();
    let rows: Vec<MotorFactors> = (0..m)
        .map(|i| MotorFactors {
            throttle: (a[(i, 0)] * k[(0, 0)]) as f32,
            roll: (a[(i, 1)] * k[(1, 1)]) as f32,
            pitch: (a[(i, 2)] * k[(2, 2)]) as f32,
            yaw: (a[(i, 3)] * k[(3, 3)]) as f32,
        })
        .collect();
    FactorTable::new(&rows).unwrap()
}

/// Peak roll, pitch and yaw error (degrees, against the attitude just before the failure) in
/// the `seconds` after motor `motor` fails completely at `speed_mps` north; and whether thrust
/// boost came on.
fn fly_failure(
    name: &str,
    motor: u8,
    aware: bool,
    speed_mps: f64,
    seconds: f64,
) -> ([f64; 3], bool) {
    let v = load(name);
    let mut eta = vec![1.0; v.motor_count()];
    eta[motor as usize - 1] = 0.0;
    let table = failure_aware_factors(&v, &eta);
    let mut sv = SimVehicle::new(v, SimVehicleConfig::default());
    sv.set_guided(GuidedCommand {
        velocity_ned_mps: Some(Vector3::new(speed_mps, 0.0, 0.0)),
        yaw_rad: Some(0.0),
        ..Default::default()
    });
    sv.run_for(10.0);
    let (r0, p0, y0) = sv.telemetry().attitude.euler_angles();
    let t0 = sv.time_s();
    sv.inject_failure(FailureEvent::complete(motor, t0, None));
    if aware {
        assert!(sv.set_factor_table(table));
    }
    let mut peak = [0.0f64; 3];
    let mut boost = false;
    for _ in 0..(seconds / sv.dt_s()) as usize {
        sv.step();
        let (r, p, y) = sv.telemetry().attitude.euler_angles();
        for (k, e) in [r - r0, p - p0, y - y0].into_iter().enumerate() {
            peak[k] = peak[k].max(wrap_deg(e).abs());
        }
        boost |= sv.fc().mixer.thrust_boost();
    }
    assert!(sv.truth().eta[motor as usize - 1] == 0.0);
    (peak, boost)
}

#[test]
fn outboard_failure_departs_under_the_nominal_mixer_and_not_under_an_aware_one() {
    // Motor 6, the paper's rear-left outboard motor, dead in hover.
    let (nominal, _) = fly_failure("octocopter", 6, false, 0.0, 5.0);
    let (aware, _) = fly_failure("octocopter", 6, true, 0.0, 5.0);
    println!("octocopter, motor 6 dead in hover: peak roll/pitch/yaw error, nominal mixer {nominal:.2?}°, failure-aware mixer {aware:.2?}°");
    assert!(
        nominal[0].max(nominal[1]) > 6.0,
        "nominal roll/pitch {nominal:?}"
    );
    assert!(nominal[2] > 6.0, "nominal yaw {nominal:?}");
    for k in 0..3 {
        assert!(
            aware[k] < nominal[k] / 5.0 && aware[k] < 1.5,
            "aware {aware:?} against nominal {nominal:?}"
        );
    }
    // At the paper's 7.5 m/s the nominal mixer departs as the paper's baseline does (Table I,
    // outboard: 8.53° roll, 9.64° pitch, 14.95° yaw); the pseudo-inverse table holds roll and
    // pitch but not yaw: rotor drag in forward flight makes a yaw moment the table's small yaw
    // room cannot hold (docs/sim.md).
    let (nominal, _) = fly_failure("octocopter", 6, false, 7.5, 5.0);
    let (aware, _) = fly_failure("octocopter", 6, true, 7.5, 5.0);
    println!("octocopter, motor 6 dead at 7.5 m/s: nominal mixer {nominal:.2?}°, failure-aware mixer {aware:.2?}° (paper Table I baseline outboard: [8.53, 9.64, 14.95]°)");
    assert!(
        nominal[0] > 6.0 && nominal[1] > 6.0 && nominal[2] > 4.0,
        "nominal {nominal:?}"
    );
    assert!(
        aware[0] < nominal[0] / 3.0 && aware[1] < nominal[1] / 3.0,
        "aware {aware:?}"
    );
}

#[test]
fn hover_failures_and_thrust_boost() {
    // ArduCopter's thrust boost needs 1 s of descent at >= 90 % throttle or with the mixer at its
    // upper limit. An inboard motor lost in hover leaves the mixer inside its range: never.
    let (inboard, boost) = fly_failure("octocopter", 1, false, 0.0, 5.0);
    println!("octocopter, motor 1 (inboard) dead in hover: peak errors {inboard:.2?}°, thrust boost {boost}");
    assert!(!boost);
    // The outboard motor 6 lost in hover: the mixer asks motor 6 for more than full thrust, so
    // limit.throttle_upper holds while the vehicle sinks, and ArduCopter's check fires.
    let (outboard, boost) = fly_failure("octocopter", 6, false, 0.0, 5.0);
    println!("octocopter, motor 6 (outboard) dead in hover: peak errors {outboard:.2?}°, thrust boost {boost}");
    assert!(
        boost,
        "the mixer saturates on this layout, which meets the condition"
    );
}

#[test]
fn thrust_boost_triggers_only_as_arducopter_does() {
    // Every hexa-X motor at 38 % thrust: 22.8 N of lift for 24.5 N of weight. The vehicle stays
    // level and sinks at full throttle, which is the condition; it must hold for a full second.
    let v = load("hexa-x");
    let mut sv = SimVehicle::new(v, SimVehicleConfig::default());
    sv.run_for(1.0);
    let t0 = sv.time_s();
    for m in 1..=6 {
        sv.inject_failure(FailureEvent::partial(m, 0.38, t0, None));
    }
    let mut first_boost = None;
    for _ in 0..(6.0 / sv.dt_s()) as usize {
        sv.step();
        if first_boost.is_none() && sv.fc().mixer.thrust_boost() {
            first_boost = Some(sv.time_s() - t0);
        }
    }
    let t = first_boost
        .expect("all motors at 38 % thrust: sinking at full throttle must trigger thrust boost");
    println!("hexa-x at 38 % thrust on every motor: thrust boost after {t:.2} s");
    assert!(
        t >= 1.0,
        "boost needs a full second of the condition, got {t}"
    );
}

fn noisy_config(seed: u64) -> SimVehicleConfig {
    SimVehicleConfig {
        sim: SimConfig {
            seed,
            wind: WindConfig {
                steady_ned_mps: Vector3::new(3.0, -1.0, 0.0),
                turbulence_std_mps: 1.0,
                turbulence_tau_s: 2.0,
            },
            imu: ImuConfig::typical(),
            ..Default::default()
        },
        ..Default::default()
    }
}

fn trajectory_bits(seed: u64) -> Vec<u64> {
    let mut sv = SimVehicle::new(load("octocopter"), noisy_config(seed));
    sv.set_trajectory(Trajectory::Rectangle {
        origin_ned_m: Vector3::new(0.0, 0.0, -10.0),
        north_m: 20.0,
        east_m: 10.0,
        speed_mps: 7.5,
        yaw_rad: 0.0,
    });
    sv.inject_failure(FailureEvent {
        motor: 6,
        start_s: 3.0,
        end_s: Some(4.0),
        kind: FailureKind::Intermittent {
            effectiveness: 0.2,
            period_s: 0.3,
            duty: 0.5,
        },
    });
    let mut bits = Vec::new();
    for _ in 0..60 {
        sv.run_for(0.1);
        let t = sv.telemetry();
        let q = t.attitude.quaternion();
        for x in t
            .position_ned_m
            .iter()
            .chain(t.velocity_ned_mps.iter())
            .chain(q.coords.iter())
            .chain(t.gyro_body_radps.iter())
            .chain(t.pwm_us.iter())
        {
            bits.push(x.to_bits());
        }
    }
    bits
}

#[test]
fn the_same_seed_gives_a_bit_identical_trajectory() {
    let a = trajectory_bits(42);
    let b = trajectory_bits(42);
    let c = trajectory_bits(43);
    assert_eq!(a, b);
    assert_ne!(
        a, c,
        "the seed must matter (turbulence and IMU noise are on)"
    );
}

#[test]
fn truth_exposes_eta_and_the_residual_aerodynamic_force() {
    let mut sv = SimVehicle::new(load("octocopter"), noisy_config(5));
    sv.set_guided(GuidedCommand {
        velocity_ned_mps: Some(Vector3::new(7.5, 0.0, 0.0)),
        yaw_rad: Some(0.0),
        ..Default::default()
    });
    sv.run_for(8.0);
    let truth = *sv.truth();
    // Flying north at 7.5 m/s into a 3 m/s tailwind... the air comes from ahead at ~4.5 m/s:
    // drag points south.
    println!("aero force NED at 7.5 m/s: {:?}", truth.aero_force_ned_n);
    assert!(
        truth.aero_force_ned_n.x < -1.0,
        "{:?}",
        truth.aero_force_ned_n
    );
    assert!(truth.eta[..8].iter().all(|&e| e == 1.0));
    sv.inject_failure(FailureEvent::partial(3, 0.4, sv.time_s(), None));
    sv.run_for(0.5);
    assert!((sv.truth().eta[2] - 0.4).abs() < 1e-12);
    assert!(
        sv.telemetry().rpm.unwrap()[2] > 0.0,
        "a weak motor still turns"
    );
    sv.inject_failure(FailureEvent::complete(4, sv.time_s(), None));
    sv.run_for(0.5);
    assert_eq!(sv.truth().eta[3], 0.0);
    assert_eq!(sv.telemetry().rpm.unwrap()[3], 0.0, "a dead motor stops");
}
