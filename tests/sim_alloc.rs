//! The simulator's step allocates nothing: physics, flight controller and the closed loop are
//! sized at construction (a counting global allocator checks it).

mod alloc_counter;

use nalgebra::Vector3;
use nfft::model::Vehicle;
use nfft::sim::{
    FailureEvent, ImuConfig, SimConfig, SimVehicle, SimVehicleConfig, Trajectory, WindConfig,
};

#[test]
fn stepping_allocates_nothing() {
    let v = Vehicle::load(format!(
        "{}/params/octocopter.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let cfg = SimVehicleConfig {
        sim: SimConfig {
            wind: WindConfig {
                steady_ned_mps: Vector3::new(2.0, 1.0, 0.0),
                turbulence_std_mps: 1.0,
                turbulence_tau_s: 2.0,
            },
            imu: ImuConfig::typical(),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut sv = SimVehicle::new(v, cfg);
    sv.set_trajectory(Trajectory::Figure8 {
        center_ned_m: Vector3::new(0.0, 0.0, -10.0),
        radius_m: 10.0,
        period_s: 20.0,
        yaw_rad: 0.0,
    });
    sv.inject_failure(FailureEvent::complete(6, 0.5, Some(1.5)));
    sv.run_for(0.1);
    alloc_counter::start();
    for _ in 0..2400 {
        sv.step();
        std::hint::black_box(sv.telemetry());
    }
    let allocations = alloc_counter::stop();
    assert_eq!(
        allocations, 0,
        "{} allocations in 2 s of flight",
        allocations
    );
}

#[test]
fn the_counter_sees_an_allocation() {
    let (n, v) = alloc_counter::count(|| Vec::<u64>::with_capacity(16));
    assert_eq!(n, 1);
    assert_eq!(v.capacity(), 16);
}
