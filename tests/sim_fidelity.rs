//! Fidelity to the real thing: the real ArduCopter SITL flights in tests/data/sitl (octa model,
//! stock firmware) against params/sitl-octa.toml flown through the same scenarios on the
//! embedded simulator. Hover PWM within 2 %, peak tilt and yaw excursion after each failure
//! within 30 %. The figures are printed side by side.

use std::collections::HashMap;

use mavlink::dialects::ardupilotmega::MavMessage;
use nalgebra::{UnitQuaternion, Vector3};
use nfft::link::tlog::Tlog;
use nfft::model::Vehicle;
use nfft::sim::fc::{FcParams, GuidedCommand};
use nfft::sim::{FailureEvent, FailureKind, SimVehicle, SimVehicleConfig};

fn data(name: &str) -> String {
    format!("{}/tests/data/sitl/{name}", env!("CARGO_MANIFEST_DIR"))
}

struct Log {
    /// (time_boot_ms, roll, pitch, yaw) in radians.
    attitude: Vec<(u32, f64, f64, f64)>,
    /// (time_boot_ms of the last ATTITUDE, servo 1..8 PWM).
    servo: Vec<(u32, [f64; 8])>,
    params: HashMap<String, f64>,
    onset_ms: u32,
    cleared_ms: u32,
    motor: u8,
    /// SIM_ENGINE_MUL as set (the sidecar's `engine_mul`; its `effectiveness` is the thrust
    /// fraction that left, measured from rpm).
    engine_mul: f64,
}

fn read_log(name: &str) -> Log {
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data(&format!("{name}.json"))).unwrap())
            .unwrap();
    let f = &side["failures"][0];
    let (records, _) = Tlog::open(data(&format!("{name}.tlog")))
        .unwrap()
        .decode_all();
    let mut log = Log {
        attitude: Vec::new(),
        servo: Vec::new(),
        params: HashMap::new(),
        onset_ms: f["onset_time_boot_ms"].as_u64().unwrap() as u32,
        cleared_ms: f["cleared_time_boot_ms"].as_u64().unwrap() as u32,
        motor: f["motor"].as_u64().unwrap() as u8,
        engine_mul: f["engine_mul"].as_f64().unwrap(),
    };
    let mut now_ms = 0;
    for r in records {
        match r.message {
            MavMessage::ATTITUDE(a) => {
                now_ms = a.time_boot_ms;
                log.attitude
                    .push((a.time_boot_ms, a.roll as f64, a.pitch as f64, a.yaw as f64));
            }
            MavMessage::SERVO_OUTPUT_RAW(s) => {
                let p = [
                    s.servo1_raw,
                    s.servo2_raw,
                    s.servo3_raw,
                    s.servo4_raw,
                    s.servo5_raw,
                    s.servo6_raw,
                    s.servo7_raw,
                    s.servo8_raw,
                ];
                log.servo.push((now_ms, p.map(f64::from)));
            }
            MavMessage::PARAM_VALUE(p) => {
                let id: String = p
                    .param_id
                    .iter()
                    .take_while(|&&c| c != 0)
                    .map(|&c| c as char)
                    .collect();
                log.params.insert(id, p.param_value as f64);
            }
            _ => {}
        }
    }
    log
}

fn tilt_deg(roll: f64, pitch: f64) -> f64 {
    (roll.cos() * pitch.cos())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

fn wrap_deg(a: f64) -> f64 {
    (a.to_degrees() + 180.0).rem_euclid(360.0) - 180.0
}

/// What a flight shows around its failure.
#[derive(Debug, Clone, Copy)]
struct Figures {
    pwm_before_us: f64,
    tilt_before_deg: f64,
    peak_tilt_deg: f64,
    yaw_excursion_deg: f64,
}

/// Figures from attitude samples (t_s relative to onset, roll, pitch, yaw) and PWM means.
fn figures(att: &[(f64, f64, f64, f64)], pwm_before_us: f64, window_s: f64) -> Figures {
    let before: Vec<_> = att.iter().filter(|a| a.0 < 0.0 && a.0 > -0.25).collect();
    let yaw0 = before.iter().map(|a| a.3).sum::<f64>() / before.len() as f64;
    let tilt_before = before.iter().map(|a| tilt_deg(a.1, a.2)).sum::<f64>() / before.len() as f64;
    let during = att.iter().filter(|a| a.0 >= 0.0 && a.0 < window_s);
    let (mut peak, mut yaw) = (0.0f64, 0.0f64);
    for a in during {
        peak = peak.max(tilt_deg(a.1, a.2));
        yaw = yaw.max(wrap_deg(a.3 - yaw0).abs());
    }
    Figures {
        pwm_before_us,
        tilt_before_deg: tilt_before,
        peak_tilt_deg: peak,
        yaw_excursion_deg: yaw,
    }
}

fn log_figures(log: &Log) -> Figures {
    let on = log.onset_ms as f64;
    let att: Vec<_> = log
        .attitude
        .iter()
        .map(|&(t, r, p, y)| ((t as f64 - on) / 1000.0, r, p, y))
        .collect();
    let pre: Vec<_> = log
        .servo
        .iter()
        .filter(|(t, _)| *t < log.onset_ms && *t + 5000 > log.onset_ms)
        .collect();
    let pwm = pre
        .iter()
        .map(|(_, p)| p.iter().sum::<f64>() / 8.0)
        .sum::<f64>()
        / pre.len() as f64;
    figures(&att, pwm, (log.cleared_ms - log.onset_ms) as f64 / 1000.0)
}

/// Flies the log's scenario on sitl-octa: `velocity` north (or hover), settle, then the failure
/// as SITL injects it (SIM_ENGINE_MUL scales the PWM above 1000 µs).
fn sim_figures(log: &Log, speed_mps: f64) -> (Figures, bool) {
    let v = Vehicle::load(format!(
        "{}/params/sitl-octa.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let mut sv = SimVehicle::new(
        v,
        SimVehicleConfig {
            battery_v: Some(12.6),
            ..Default::default()
        },
    );
    if speed_mps > 0.0 {
        sv.set_guided(GuidedCommand {
            velocity_ned_mps: Some(Vector3::new(speed_mps, 0.0, 0.0)),
            yaw_rad: Some(0.0),
            ..Default::default()
        });
    }
    sv.run_for(20.0);
    let window = (log.cleared_ms - log.onset_ms) as f64 / 1000.0;
    let t0 = sv.time_s();
    let mut att = Vec::new();
    let mut pwm_sum = 0.0;
    let mut pwm_n = 0.0;
    // 5 s before, sampled at the log's ~200 Hz.
    sv.run_for(-0.0);
    let sample = |sv: &SimVehicle, t0: f64, att: &mut Vec<(f64, f64, f64, f64)>| {
        let q: UnitQuaternion<f64> = sv.telemetry().attitude;
        let (r, p, y) = q.euler_angles();
        att.push((sv.time_s() - t0 - 5.0, r, p, y));
    };
    for _ in 0..1000 {
        sv.run_for(0.005);
        sample(&sv, t0, &mut att);
        pwm_sum += sv.telemetry().pwm_us[..8].iter().sum::<f64>() / 8.0;
        pwm_n += 1.0;
    }
    let onset = sv.time_s();
    sv.inject_failure(FailureEvent {
        motor: log.motor,
        start_s: onset,
        end_s: Some(onset + window),
        kind: FailureKind::PwmMultiplier {
            multiplier: log.engine_mul,
        },
    });
    let mut boost = false;
    for _ in 0..(window / 0.005) as usize {
        sv.run_for(0.005);
        sample(&sv, t0, &mut att);
        boost |= sv.fc().mixer.thrust_boost();
    }
    (figures(&att, pwm_sum / pwm_n, window), boost)
}

fn within(sim: f64, real: f64, tol: f64) -> bool {
    (sim - real).abs() <= tol * real.abs()
}

fn compare(name: &str, speed_mps: f64) -> (Figures, Figures) {
    let log = read_log(name);
    let real = log_figures(&log);
    let (sim, boost) = sim_figures(&log, speed_mps);
    println!(
        "{name}: motor {} at SIM_ENGINE_MUL {}",
        log.motor, log.engine_mul
    );
    println!(
        "  {:<28} {:>10} {:>10} {:>8}",
        "", "SITL", "nfft sim", "diff"
    );
    for (label, r, s) in [
        (
            "PWM before onset (µs)",
            real.pwm_before_us,
            sim.pwm_before_us,
        ),
        (
            "tilt before onset (°)",
            real.tilt_before_deg,
            sim.tilt_before_deg,
        ),
        (
            "peak tilt after onset (°)",
            real.peak_tilt_deg,
            sim.peak_tilt_deg,
        ),
        (
            "yaw excursion (°)",
            real.yaw_excursion_deg,
            sim.yaw_excursion_deg,
        ),
    ] {
        println!(
            "  {label:<28} {r:>10.2} {s:>10.2} {:>+7.1}%",
            100.0 * (s - r) / r
        );
    }
    // The real SITL never engaged thrust boost in these flights (shared/data/sitl/README.md).
    assert!(!boost, "{name}: thrust boost engaged; ArduCopter's did not");
    (real, sim)
}

#[test]
fn hover_m1_dead_matches_real_sitl() {
    let (real, sim) = compare("hover-m1-dead", 0.0);
    assert!(
        within(sim.pwm_before_us, real.pwm_before_us, 0.02),
        "hover PWM {sim:?} vs {real:?}"
    );
    assert!(
        within(sim.peak_tilt_deg, real.peak_tilt_deg, 0.30),
        "peak tilt {sim:?} vs {real:?}"
    );
    assert!(
        within(sim.yaw_excursion_deg, real.yaw_excursion_deg, 0.30),
        "yaw {sim:?} vs {real:?}"
    );
}

#[test]
fn fwd5_m6_half_matches_real_sitl() {
    let (real, sim) = compare("fwd5-m6-half", 5.0);
    assert!(
        within(sim.pwm_before_us, real.pwm_before_us, 0.02),
        "PWM {sim:?} vs {real:?}"
    );
    assert!(
        within(sim.peak_tilt_deg, real.peak_tilt_deg, 0.30),
        "peak tilt {sim:?} vs {real:?}"
    );
    assert!(
        within(sim.yaw_excursion_deg, real.yaw_excursion_deg, 0.30),
        "yaw {sim:?} vs {real:?}"
    );
}

#[test]
fn sitl_octa_parameters_are_the_ones_sitl_flew_with() {
    let log = read_log("hover-m1-dead");
    let v = Vehicle::load(format!(
        "{}/params/sitl-octa.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let c = v.output_chain();
    let p = |k: &str| {
        *log.params
            .get(k)
            .unwrap_or_else(|| panic!("{k} not in the log"))
    };
    for (k, ours) in [
        ("MOT_PWM_MIN", c.pwm_min_us),
        ("MOT_PWM_MAX", c.pwm_max_us),
        ("MOT_SPIN_MIN", c.spin_min),
        ("MOT_SPIN_MAX", c.spin_max),
        ("MOT_SPIN_ARM", c.spin_arm),
        ("MOT_THST_EXPO", c.thrust_expo),
        ("MOT_THST_HOVER", c.thrust_hover),
        ("MOT_YAW_HEADROOM", c.yaw_headroom),
        ("MOT_BAT_VOLT_MAX", c.bat_volt_max_v),
        ("MOT_BAT_VOLT_MIN", c.bat_volt_min_v),
    ] {
        assert!(
            (p(k) - ours).abs() < 1e-5 * p(k).abs().max(1.0),
            "{k}: log {} vehicle file {ours}",
            p(k)
        );
    }
    let fc = FcParams::for_vehicle(&v);
    let deg = std::f64::consts::PI / 180.0;
    for (k, ours) in [
        ("ATC_RAT_RLL_P", fc.rate_roll.p),
        ("ATC_RAT_RLL_I", fc.rate_roll.i),
        ("ATC_RAT_RLL_D", fc.rate_roll.d),
        ("ATC_RAT_RLL_IMAX", fc.rate_roll.imax),
        ("ATC_RAT_PIT_P", fc.rate_pitch.p),
        ("ATC_RAT_YAW_P", fc.rate_yaw.p),
        ("ATC_RAT_YAW_I", fc.rate_yaw.i),
        ("ATC_RAT_YAW_FLTE", fc.rate_yaw.filt_e_hz),
        ("ATC_ANG_RLL_P", fc.angle_p[0]),
        ("ATC_ANG_YAW_P", fc.angle_p[2]),
        ("ATC_ACCEL_R_MAX", fc.accel_max_radss[0] / deg * 100.0),
        ("ATC_ACCEL_Y_MAX", fc.accel_max_radss[2] / deg * 100.0),
        ("ATC_INPUT_TC", fc.input_tc_s),
        ("PSC_POSXY_P", fc.pos_xy_p),
        ("PSC_VELXY_P", fc.vel_xy.p),
        ("PSC_VELXY_I", fc.vel_xy.i),
        ("PSC_VELXY_D", fc.vel_xy.d),
        ("PSC_POSZ_P", fc.pos_z_p),
        ("PSC_VELZ_P", fc.vel_z.p),
        ("PSC_ACCZ_P", fc.accel_z.p * 10.0),
        ("PSC_ACCZ_I", fc.accel_z.i * 10.0),
        ("PSC_ACCZ_IMAX", fc.accel_z.imax * 1000.0),
        ("ANGLE_MAX", fc.angle_max_rad / deg * 100.0),
        ("SCHED_LOOP_RATE", fc.loop_rate_hz),
        (
            "SIM_RATE_HZ",
            nfft::sim::SimConfig::default().physics_rate_hz,
        ),
        ("INS_GYRO_FILTER", fc.gyro_filter_hz),
        ("MOT_SPOOL_TIME", fc.spool_time_s),
    ] {
        assert!(
            (p(k) - ours).abs() < 1e-4 * p(k).abs().max(1.0),
            "{k}: log {} simulator {ours}",
            p(k)
        );
    }
}

/// Speed along north after holding `offset_mps2` north for `hold_s`, re-issued every 10 ms as
/// nfft_mixer.lua does, while guided flies 6 m/s north.
fn speed_with_held_offset(offset_mps2: f64, hold_s: f64) -> f64 {
    let v = Vehicle::load(format!(
        "{}/params/sitl-octa.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let mut sv = SimVehicle::new(v, SimVehicleConfig::default());
    sv.set_guided(GuidedCommand {
        velocity_ned_mps: Some(Vector3::new(6.0, 0.0, 0.0)),
        yaw_rad: Some(0.0),
        ..Default::default()
    });
    sv.run_for(15.0);
    let a = Vector3::new(offset_mps2, 0.0, 0.0);
    for _ in 0..(hold_s / 0.01).round() as usize {
        sv.set_posvelaccel_offset(Vector3::zeros(), Vector3::zeros(), a);
        sv.run_for(0.01);
    }
    sv.telemetry().velocity_ned_mps.x
}

/// Real SITL, given the bridge's drag feed-forward whole (3 m/s² along travel), flew commanded
/// 6 m/s legs at 8.3–10.4 m/s (docs/sitl.md): AC_PosControl shapes an acceleration offset as a
/// trajectory whose correction is held to the guidance's 2.5 m/s², so what exceeds that becomes
/// speed, and an offset below it becomes a displacement. The embedded vehicle does the same.
#[test]
fn a_held_acceleration_offset_becomes_speed_as_on_arducopter() {
    let above = speed_with_held_offset(3.0, 6.0);
    let below = speed_with_held_offset(1.5, 6.0);
    println!("6 m/s commanded: 3.0 m/s² held 6 s → {above:.2} m/s; 1.5 m/s² → {below:.2} m/s");
    assert!(above > 8.0, "{above}");
    assert!((below - 6.0).abs() < 0.3, "{below}");
}
