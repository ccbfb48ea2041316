//! `sim_realtime_factor`: simulated seconds per wall-clock second for the embedded vehicle
//! (params/octocopter.toml, physics at the default rate, flight controller at 400 Hz) flying the
//! paper's 7.5 m/s rectangle in steady wind plus turbulence with IMU noise, on one core.

use std::time::Instant;

use nalgebra::Vector3;

use super::Report;
use crate::model::Vehicle;
use crate::sim::{ImuConfig, SimConfig, SimVehicle, SimVehicleConfig, Trajectory, WindConfig};

const SIM_SECONDS: f64 = 30.0;
const RUNS: usize = 3;

/// The octocopter file: the crate's own copy, so the benchmark runs from any directory.
const OCTOCOPTER_TOML: &str = include_str!("../../params/octocopter.toml");

pub fn realtime_factor() -> Option<f64> {
    let vehicle = Vehicle::from_toml_str(
        OCTOCOPTER_TOML,
        std::path::Path::new("params/octocopter.toml"),
    )
    .ok()?;
    let mut factors = Vec::with_capacity(RUNS);
    for run in 0..RUNS {
        let cfg = SimVehicleConfig {
            sim: SimConfig {
                seed: 7 + run as u64,
                wind: WindConfig {
                    steady_ned_mps: Vector3::new(3.0, 2.0, 0.0),
                    turbulence_std_mps: 1.0,
                    turbulence_tau_s: 2.0,
                },
                imu: ImuConfig::typical(),
                ..Default::default()
            },
            ..Default::default()
        };
        let mut sv = SimVehicle::new(vehicle.clone(), cfg);
        sv.set_trajectory(Trajectory::Rectangle {
            origin_ned_m: Vector3::new(0.0, 0.0, -10.0),
            north_m: 40.0,
            east_m: 20.0,
            speed_mps: 7.5,
            yaw_rad: 0.0,
        });
        let t0 = Instant::now();
        sv.run_for(SIM_SECONDS);
        let wall = t0.elapsed().as_secs_f64();
        // Keep the result observable so the work cannot be optimised away.
        std::hint::black_box(sv.telemetry());
        factors.push(SIM_SECONDS / wall.max(1e-9));
    }
    factors.sort_by(|a, b| a.total_cmp(b));
    Some(factors[RUNS / 2])
}

pub fn run(report: &mut Report) {
    if let Some(f) = realtime_factor() {
        report.insert_number("sim_realtime_factor", f);
    }
}
