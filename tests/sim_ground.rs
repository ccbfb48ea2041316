//! On the ground: disarmed and armed outputs, take-off, landing and disarm, SITL-style engine
//! failure parameters, and bad commands refused without harm.

use nalgebra::Vector3;
use nfft::model::Vehicle;
use nfft::sim::fc::GuidedCommand;
use nfft::sim::{FlightPhase, SimError, SimVehicle, SimVehicleConfig};

fn on_ground(name: &str) -> SimVehicle {
    let v = Vehicle::load(format!("{}/params/{name}.toml", env!("CARGO_MANIFEST_DIR"))).unwrap();
    SimVehicle::new(
        v,
        SimVehicleConfig {
            start_position_ned_m: Vector3::zeros(),
            start_disarmed: true,
            ..Default::default()
        },
    )
}

#[test]
fn arm_take_off_hold_land_and_disarm() {
    let mut sv = on_ground("sitl-octa");
    assert_eq!(sv.phase(), FlightPhase::Disarmed);
    sv.run_for(1.0);
    assert!(sv.on_ground());
    assert!(sv.telemetry().pwm_us[..8].iter().all(|&p| p == 1000.0));
    // The IMU of a copter at rest reads 1 g up.
    assert!((sv.telemetry().specific_force_body_mps2.z + 9.80665).abs() < 1e-9);
    assert_eq!(sv.takeoff(10.0), Err(SimError::NotArmed));
    sv.arm().unwrap();
    assert_eq!(sv.arm(), Err(SimError::AlreadyArmed));
    sv.run_for(1.0);
    assert!(
        sv.telemetry().pwm_us[..8]
            .iter()
            .all(|&p| (p - 1100.0).abs() < 1e-9),
        "MOT_SPIN_ARM"
    );
    assert!(sv.on_ground(), "spin-arm does not lift");
    assert!(matches!(
        sv.takeoff(f64::NAN),
        Err(SimError::BadAltitude(_))
    ));
    assert!(matches!(sv.takeoff(-3.0), Err(SimError::BadAltitude(_))));
    sv.takeoff(10.0).unwrap();
    sv.run_for(15.0);
    let t = sv.telemetry();
    println!("after take-off: {:?}", t.position_ned_m);
    assert!((t.position_ned_m.z + 10.0).abs() < 0.1 && t.position_ned_m.xy().norm() < 0.1);
    assert_eq!(sv.disarm(), Err(SimError::Flying));
    sv.land();
    let mut landed_at = None;
    for _ in 0..400 {
        sv.run_for(0.1);
        if landed_at.is_none() && sv.phase() == FlightPhase::Disarmed {
            landed_at = Some(sv.time_s());
        }
    }
    assert!(
        landed_at.is_some(),
        "landing must end disarmed on the ground"
    );
    assert!(sv.on_ground() && sv.telemetry().pwm_us[0] == 1000.0);
}

#[test]
fn sitl_engine_failure_parameters_act_like_sitl() {
    let v = Vehicle::load(format!(
        "{}/params/sitl-octa.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let mut sv = SimVehicle::new(v, SimVehicleConfig::default());
    sv.run_for(1.0);
    // SIM_ENGINE_FAIL = 1 (SERVO1), SIM_ENGINE_MUL = 0.
    sv.set_sitl_engine_failure(0b1, 0.0);
    sv.run_for(1.0);
    assert_eq!(sv.truth().eta[0], 0.0);
    assert!(sv.truth().eta[1..8].iter().all(|&e| e == 1.0));
    // Moved to SERVO6 at 0.5: motor 1 recovers, motor 6 loses most of its thrust.
    sv.set_sitl_engine_failure(0b10_0000, 0.5);
    sv.run_for(1.0);
    let eta = sv.truth().eta;
    assert_eq!(eta[0], 1.0);
    assert!(eta[5] > 0.1 && eta[5] < 0.5, "η6 = {}", eta[5]);
    // Cleared.
    sv.set_sitl_engine_failure(0, 0.0);
    sv.run_for(1.0);
    assert!(sv.truth().eta[..8].iter().all(|&e| e == 1.0));
}

#[test]
fn non_finite_commands_are_ignored() {
    let v = Vehicle::load(format!("{}/params/quad-x.toml", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let mut sv = SimVehicle::new(v, SimVehicleConfig::default());
    sv.run_for(1.0);
    sv.set_guided(GuidedCommand {
        position_ned_m: Some(Vector3::new(f64::NAN, 0.0, -10.0)),
        yaw_rad: Some(f64::INFINITY),
        ..Default::default()
    });
    sv.set_posvelaccel_offset(
        Vector3::zeros(),
        Vector3::zeros(),
        Vector3::new(f64::NAN, 1.0, 0.0),
    );
    sv.set_sitl_engine_failure(0b1, f64::NAN);
    sv.run_for(3.0);
    let t = sv.telemetry();
    assert!(t.position_ned_m.iter().all(|x| x.is_finite()));
    assert!(t.pwm_us.iter().all(|x| x.is_finite()));
    assert!(
        (t.position_ned_m - Vector3::new(0.0, 0.0, -10.0)).norm() < 0.05,
        "{:?}",
        t.position_ned_m
    );
}

#[test]
fn the_airframe_takes_any_pwm_without_breaking() {
    use nfft::sim::{BodyState, Sim, SimConfig};
    let v = Vehicle::load(format!(
        "{}/params/octocopter.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let mut sim = Sim::new(
        &v,
        SimConfig::default(),
        BodyState::at_rest(Vector3::new(0.0, 0.0, -20.0), 0.0),
    );
    let junk = [
        f64::NAN,
        f64::INFINITY,
        -1e9,
        1e9,
        0.0,
        2000.0,
        1500.0,
        f64::NEG_INFINITY,
    ];
    for k in 0..6000 {
        let pwm: Vec<f64> = (0..8).map(|i| junk[(i + k / 500) % junk.len()]).collect();
        sim.step(&pwm[..(k % 9)]);
        let s = sim.state();
        assert!(
            s.position_ned_m
                .iter()
                .chain(s.velocity_ned_mps.iter())
                .chain(s.rate_body_radps.iter())
                .all(|x| x.is_finite()),
            "step {k}: {s:?}"
        );
        assert!(sim.truth().eta.iter().all(|e| (0.0..=1.0).contains(e)));
    }
}
