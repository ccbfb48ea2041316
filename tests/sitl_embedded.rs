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
