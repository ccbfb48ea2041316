//! Training data without hardware: the embedded vehicle (physics + ArduCopter-faithful
//! controller, in process, as fast as the CPU goes) flies random trajectories in a steady
//! wind plus turbulence, one telemetry CSV per wind condition (`nfft sim --record`).

use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::telemetry_csv::{CsvError, CsvWriter, TelemetryRow};
use crate::model::Vehicle;
use crate::sim::rng::Rng;
use crate::sim::{ImuConfig, SimConfig, SimVehicle, SimVehicleConfig, Trajectory, WindConfig};

#[derive(Clone, Debug, PartialEq)]
pub struct RecordConfig {
    /// Steady wind speed of each condition, m/s; the direction is drawn from the seed.
    pub winds_mps: Vec<f64>,
    /// Simulated seconds flown per condition.
    pub seconds_per_condition: f64,
    /// Telemetry rows per second (one per IMU sample).
    pub rate_hz: f64,
    /// Turbulence standard deviation per axis, m/s.
    pub gusts_mps: f64,
    /// Largest commanded ground speed, m/s.
    pub max_speed_mps: f64,
    pub seed: u64,
}

impl Default for RecordConfig {
    fn default() -> Self {
        RecordConfig {
            winds_mps: vec![0.0, 1.2, 2.4, 3.6, 4.8, 6.0],
            seconds_per_condition: 100.0,
            rate_hz: 200.0,
            gusts_mps: 0.5,
            max_speed_mps: 7.0,
            seed: 1,
        }
    }
}

/// What one condition's flight was.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedCondition {
    pub file: PathBuf,
    pub wind_ned_mps: Vector3<f64>,
    pub rows: usize,
    /// Mean magnitude of the true aerodynamic residual force, N (the simulator's truth).
    pub mean_true_force_n: f64,
}

/// A random guided trajectory: figure-8s, straight legs and hovers, 6–15 s each, at random
/// yaw, between 10 and 25 m up.
fn random_segment(rng: &mut Rng, here: Vector3<f64>, max_speed_mps: f64) -> (Trajectory, f64) {
    let duration = 6.0 + 9.0 * rng.uniform();
    let yaw = (rng.uniform() * 2.0 - 1.0) * std::f64::consts::PI;
    let altitude = -(10.0 + 15.0 * rng.uniform());
    let pick = rng.uniform();
    let tr = if pick < 0.4 {
        let radius = 4.0 + 11.0 * rng.uniform();
        let speed = 2.0 + (max_speed_mps - 2.0).max(0.0) * rng.uniform();
        Trajectory::Figure8 {
            center_ned_m: Vector3::new(here.x, here.y, altitude),
            radius_m: radius,
            period_s: 2.0 * std::f64::consts::PI * radius / speed,
            yaw_rad: yaw,
        }
    } else if pick < 0.8 {
        let heading = rng.uniform() * 2.0 * std::f64::consts::PI;
        let speed = max_speed_mps * rng.uniform();
        let climb = (here.z - altitude).clamp(-1.0, 1.0) * 0.5;
        Trajectory::Velocity {
            velocity_ned_mps: Vector3::new(speed * heading.cos(), speed * heading.sin(), -climb),
            yaw_rad: yaw,
        }
    } else {
        Trajectory::Hover {
            position_ned_m: Vector3::new(here.x, here.y, altitude),
            yaw_rad: yaw,
        }
    };
    (tr, duration)
}

/// Flies one condition and writes its CSV.
pub fn record_condition(
    vehicle: &Vehicle,
    wind_ned_mps: Vector3<f64>,
    cfg: &RecordConfig,
    seed: u64,
    path: &Path,
) -> Result<RecordedCondition, CsvError> {
    let sim_cfg = SimVehicleConfig {
        sim: SimConfig {
            seed,
            wind: WindConfig {
                steady_ned_mps: wind_ned_mps,
                turbulence_std_mps: cfg.gusts_mps.max(0.0),
                ..WindConfig::default()
            },
            imu: ImuConfig::typical(),
            // No ground: a random leg must not end the flight in a field.
            ground_z_ned_m: None,
            ..SimConfig::default()
        },
        start_position_ned_m: Vector3::new(0.0, 0.0, -15.0),
        ..SimVehicleConfig::default()
    };
    let mut sim = SimVehicle::new(vehicle.clone(), sim_cfg);
    let mut rng = Rng::new(seed ^ 0x5eed_7a1e);
    let mut out = CsvWriter::create(path, vehicle.motor_count())?;
    let every = ((1.0 / sim.dt_s()) / cfg.rate_hz.clamp(1.0, 1.0 / sim.dt_s()))
        .round()
        .max(1.0) as u64;
    let total_steps = (cfg.seconds_per_condition.max(0.0) / sim.dt_s()).round() as u64;
    let mut segment_end_s = 0.0;
    let mut rows = 0;
    let mut force_sum = 0.0;
    for k in 0..total_steps {
        if sim.time_s() >= segment_end_s {
            let here = sim.truth().state.position_ned_m;
            let (tr, d) = random_segment(&mut rng, here, cfg.max_speed_mps);
            sim.set_trajectory(tr);
            segment_end_s = sim.time_s() + d;
        }
        sim.step();
        if k % every == 0 {
            out.write(&TelemetryRow::from_sim(&sim.telemetry()))?;
            rows += 1;
            force_sum += sim.truth().aero_force_ned_n.norm();
        }
    }
    out.finish()?;
    Ok(RecordedCondition {
        file: path.to_path_buf(),
        wind_ned_mps,
        rows,
        mean_true_force_n: force_sum / rows.max(1) as f64,
    })
}

/// Flies every condition of `cfg` into `dir` (`wind_<speed>.csv`).
pub fn record(
    vehicle: &Vehicle,
    cfg: &RecordConfig,
    dir: &Path,
) -> Result<Vec<RecordedCondition>, CsvError> {
    std::fs::create_dir_all(dir).map_err(|source| CsvError::Write {
        file: dir.to_path_buf(),
        source,
    })?;
    let mut rng = Rng::new(cfg.seed);
    let mut out = Vec::new();
    for (k, &w) in cfg.winds_mps.iter().enumerate() {
        let heading = rng.uniform() * 2.0 * std::f64::consts::PI;
        let wind = Vector3::new(w * heading.cos(), w * heading.sin(), 0.0);
        let path = dir.join(format!("wind_{w:.1}.csv"));
        let seed = cfg.seed.wrapping_mul(1000).wrapping_add(k as u64 + 1);
        out.push(record_condition(vehicle, wind, cfg, seed, &path)?);
    }
    Ok(out)
}
