//! The embedded vehicle as `nfft sim` serves it: real lua/ scripts on the simulated octocopter.

use std::path::Path;

use nfft::model::Vehicle;
use nfft::sim::SimVehicleConfig;
use nfft::sitl::embedded::EmbeddedVehicle;
use nfft::sitl::runner::SimulatedAutopilot;
use nfft::sitl::{Autopilot, CopterMode};

fn octa() -> EmbeddedVehicle {
    let v = Vehicle::load("params/sitl-octa.toml").unwrap();
    EmbeddedVehicle::new(
        v,
        SimVehicleConfig::default(),
        Some(Path::new("lua")),
        &[Path::new("params/sitl-octa.parm")],
        Some(0),
    )
    .unwrap()
}

fn quad() -> EmbeddedVehicle {
    let v = Vehicle::load("params/quad-x.toml").unwrap();
    EmbeddedVehicle::new(
        v,
        SimVehicleConfig::default(),
        Some(Path::new("lua")),
        &[Path::new("params/sitl-quad.parm")],
        Some(0),
    )
    .unwrap()
}

fn run(ev: &mut EmbeddedVehicle, seconds: f64) {
    let n = (seconds / ev.dt_s()).round() as usize;
    for _ in 0..n {
        ev.step();
    }
}

#[test]
fn scripts_install_the_mixer_then_the_vehicle_arms_takes_off_and_lands() {
    let mut ev = octa();
    run(&mut ev, 1.0);
    assert!(ev.host().errors().is_empty(), "{:?}", ev.host().errors());
    assert!(
        ev.host().state().motors.initialized,
        "mixer script did not init Motors_dynamic"
    );
    assert_eq!(
        ev.snapshot().servo_pwm_us,
        vec![1000; 8],
        "disarmed outputs sit at MOT_PWM_MIN"
    );

    ev.arm().unwrap();
    assert_eq!(ev.mode(), CopterMode::Guided);
    ev.takeoff(10.0).unwrap();
    run(&mut ev, 15.0);
    let s = ev.snapshot();
    assert!(
        (s.position_ned_m.z + 10.0).abs() < 0.5,
        "altitude {}",
        -s.position_ned_m.z
    );
    let mean_pwm = s.servo_pwm_us.iter().map(|&p| f64::from(p)).sum::<f64>() / 8.0;
    assert!(
        mean_pwm > 1300.0 && mean_pwm < 1700.0,
        "hover pwm {mean_pwm}"
    );

    ev.set_mode(CopterMode::Land).unwrap();
    run(&mut ev, 30.0);
    assert!(
        !ev.armed(),
        "did not disarm after landing at z {}",
        ev.snapshot().position_ned_m.z
    );
}

#[test]
fn arming_refuses_a_scripting_frame_without_its_motor_map() {
    let mut ev = octa();
    run(&mut ev, 0.5);
    assert!(ev.param_set("SERVO3_FUNCTION", 0.0));
    let err = ev.arm().unwrap_err();
    assert!(err.contains("SERVO3_FUNCTION"), "{err}");
    assert!(!ev.param_set("NO_SUCH_PARAM", 1.0));
}

#[test]
fn sim_engine_params_fail_and_restore_a_motor() {
    let mut ev = octa();
    run(&mut ev, 0.5);
    ev.arm().unwrap();
    ev.takeoff(10.0).unwrap();
    run(&mut ev, 12.0);
    let yaw0 = ev.snapshot().attitude.euler_angles().2;
    assert!(ev.param_set("SIM_ENGINE_MUL", 0.0));
    assert!(ev.param_set("SIM_ENGINE_FAIL", 1.0));
    run(&mut ev, 2.0);
    assert_eq!(ev.snapshot().servo_pwm_us.len(), 8);
    let yaw1 = ev.snapshot().attitude.euler_angles().2;
    assert!(
        (yaw1 - yaw0).abs().to_degrees() > 1.0,
        "no yaw departure after motor 1 died: {yaw0} → {yaw1}"
    );
    assert!(ev.param_set("SIM_ENGINE_FAIL", 0.0));
    run(&mut ev, 5.0);
    assert!((ev.snapshot().position_ned_m.z + 10.0).abs() < 1.0);
}

fn octa_with_extra_parm(tag: &str, extra: &str) -> EmbeddedVehicle {
    let dir = std::env::temp_dir().join(format!("nfft-sitl-embedded-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let extra_path = dir.join("extra.parm");
    std::fs::write(&extra_path, extra).unwrap();
    let v = Vehicle::load("params/sitl-octa.toml").unwrap();
    EmbeddedVehicle::new(
        v,
        SimVehicleConfig::default(),
        Some(Path::new("lua")),
        &[Path::new("params/sitl-octa.parm"), &extra_path],
        Some(0),
    )
    .unwrap()
}

#[test]
fn script_parameters_in_a_parm_file_are_ignored_and_param_set_afterwards_sticks() {
    // As on SITL with -w: the scripts create NFFI_*/NFFT_* after the defaults files are read.
    let mut ev = octa_with_extra_parm("params", "NFFI_ENABLE 1\nNFFT_TIMEOUT 2\n");
    run(&mut ev, 0.5);
    let ignored = ev.host().ignored_defaults();
    assert!(
        ignored.contains(&("NFFI_ENABLE".to_string(), 1.0))
            && ignored.contains(&("NFFT_TIMEOUT".to_string(), 2.0)),
        "{ignored:?}"
    );
    assert_eq!(
        ev.host().state().param("NFFI_ENABLE"),
        Some(0.0),
        "the script's default"
    );
    assert_ne!(ev.host().state().param("NFFT_TIMEOUT"), Some(2.0));
    assert!(ev.param_set("NFFI_ENABLE", 1.0));
    run(&mut ev, 0.5);
    assert_eq!(ev.host().state().param("NFFI_ENABLE"), Some(1.0));
}

#[test]
fn a_mixer_script_over_its_budget_at_load_leaves_a_vehicle_that_boots_but_cannot_arm() {
    // The floor of SCR_VM_I_COUNT: no mixer set-up fits in 1000 instructions.
    let mut ev = octa_with_extra_parm("budget", "SCR_VM_I_COUNT 1000\n");
    run(&mut ev, 0.5);
    let over = ev
        .host()
        .state()
        .texts_with("Lua: ./scripts/nfft_mixer.lua exceeded time limit")
        .len();
    assert_eq!(over, 1, "{:?}", ev.host().state().gcs);
    assert!(!ev.host().is_running("nfft_mixer.lua"));
    assert!(!ev.host().state().motors.initialized);
    let err = ev.arm().unwrap_err();
    assert_eq!(err, "Arm: Motors: Check frame class and type");
}

/// MAV_CMD_DO_PARACHUTE's release, as Copter::parachute_manual_release checks it: nothing
/// with CHUTE_ENABLED 0, "Too low" under CHUTE_ALT_MIN, else released: the motors stop and the
/// quad comes down under the canopy at a few m/s instead of falling.
#[test]
fn the_parachute_releases_only_when_enabled_and_high_enough_then_the_quad_descends_under_it() {
    let mut ev = quad();
    run(&mut ev, 1.0);
    ev.arm().unwrap();
    ev.takeoff(20.0).unwrap();
    run(&mut ev, 15.0);
    ev.release_parachute().unwrap();
    assert!(ev.armed(), "CHUTE_ENABLED 0: nothing happens");
    assert!(ev.param_set("CHUTE_ENABLED", 1.0) && ev.param_set("CHUTE_ALT_MIN", 30.0));
    assert_eq!(
        ev.release_parachute(),
        Err("Parachute: Too low".to_string())
    );
    assert!(ev.armed());
    assert!(ev.param_set("CHUTE_ALT_MIN", 10.0));
    ev.release_parachute().unwrap();
    assert!(!ev.armed(), "the release disarms");
    run(&mut ev, 3.0);
    let s = ev.snapshot();
    assert!(
        s.servo_pwm_us.iter().all(|&p| p == 1000),
        "{:?}",
        s.servo_pwm_us
    );
    let sink = s.velocity_ned_mps.z;
    assert!(
        sink > 2.0 && sink < 6.0,
        "descent under the canopy {sink:.1} m/s"
    );
    assert!(-s.position_ned_m.z > 2.0, "still coming down");
    run(&mut ev, 10.0);
    assert!(-ev.snapshot().position_ned_m.z < 0.5, "landed");
}

/// ArduCopter's own release on loss of control (crash_check.cpp, fc/parachute_check.rs): the
/// quad-X that loses a motor at 30 m tumbles, and with CHUTE_ENABLED the crash check releases
/// once 30° of attitude error has lasted a second while falling; without it, never.
#[test]
fn the_crash_check_releases_the_parachute_a_second_into_a_quads_tumble() {
    let released_after = |chute: bool| -> Option<f64> {
        let mut ev = quad();
        run(&mut ev, 1.0);
        assert!(ev.param_set("CHUTE_ENABLED", if chute { 1.0 } else { 0.0 }));
        ev.arm().unwrap();
        ev.takeoff(30.0).unwrap();
        run(&mut ev, 20.0);
        assert!(-ev.snapshot().position_ned_m.z > 29.0);
        let (mut msgs, mut texts) = (Vec::new(), Vec::new());
        ev.drain(&mut msgs, &mut texts);
        assert!(ev.param_set("SIM_ENGINE_MUL", 0.0) && ev.param_set("SIM_ENGINE_FAIL", 1.0));
        let onset = ev.time_us();
        let n = (4.0 / ev.dt_s()).round() as usize;
        for _ in 0..n {
            ev.step();
            texts.clear();
            ev.drain(&mut msgs, &mut texts);
            if texts.iter().any(|(_, t)| t == "Parachute: Released") {
                assert!(!ev.armed(), "the release disarms");
                return Some((ev.time_us() - onset) as f64 * 1e-6);
            }
        }
        None
    };
    let with = released_after(true);
    eprintln!("crash-check release {with:?} s after the motor loss");
    let t = with.expect("no release in 4 s of tumbling");
    assert!(t > 1.0 && t < 2.0, "released {t:.3} s after the onset");
    assert_eq!(released_after(false), None);
}
