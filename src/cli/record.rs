//! `nfft record`: training data for `nfft train` without hardware. The embedded vehicle
//! (physics + ArduCopter-faithful controller) flies random trajectories in process, much
//! faster than real time, one telemetry CSV per wind condition (docs/learn.md).

use std::path::PathBuf;

use super::assets::resolve;
use crate::learn::record::{record, RecordConfig};
use crate::model::Vehicle;

#[derive(clap::Args, Clone, Debug)]
pub struct RecordArgs {
    /// Directory the CSV files go to (`wind_<speed>.csv`).
    #[arg(long, default_value = "nfft-data")]
    pub out: PathBuf,
    /// Vehicle file.
    #[arg(long, default_value = "params/octocopter.toml")]
    pub vehicle: PathBuf,
    /// Steady wind speed of each condition, m/s (directions drawn from the seed).
    #[arg(long, allow_hyphen_values = true, value_delimiter = ',', default_value = "0,1.2,2.4,3.6,4.8,6", value_parser = crate::cli::validate::f64_in(0.0, super::sim::MAX_WIND_MPS))]
    pub winds: Vec<f64>,
    /// Simulated seconds per condition.
    #[arg(long, allow_hyphen_values = true, default_value_t = 100.0, value_parser = crate::cli::validate::f64_above(0.0, 1e6))]
    pub duration: f64,
    /// Turbulence standard deviation per axis, m/s.
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.5, value_parser = crate::cli::validate::f64_in(0.0, super::sim::MAX_GUSTS_MPS))]
    pub gusts: f64,
    /// Largest commanded ground speed, m/s.
    #[arg(long, allow_hyphen_values = true, default_value_t = 7.0, value_parser = crate::cli::validate::f64_above(0.0, 50.0))]
    pub max_speed: f64,
    /// Telemetry rows per simulated second.
    #[arg(long, allow_hyphen_values = true, default_value_t = 200.0, value_parser = crate::cli::validate::f64_above(0.0, 10_000.0))]
    pub rate_hz: f64,
    #[arg(long, allow_hyphen_values = true, default_value_t = 1)]
    pub seed: u64,
}

pub fn main(args: RecordArgs) -> anyhow::Result<()> {
    let vehicle = Vehicle::load(resolve(&args.vehicle))?;
    let cfg = RecordConfig {
        winds_mps: args.winds.clone(),
        seconds_per_condition: args.duration,
        rate_hz: args.rate_hz,
        gusts_mps: args.gusts,
        max_speed_mps: args.max_speed,
        seed: args.seed,
    };
    let started = std::time::Instant::now();
    for c in record(&vehicle, &cfg, &args.out)? {
        eprintln!(
            "nfft record: {} ({} rows, wind {:.1} m/s, mean true aerodynamic force {:.2} N)",
            c.file.display(),
            c.rows,
            c.wind_ned_mps.norm(),
            c.mean_true_force_n
        );
    }
    eprintln!(
        "nfft record: {:.0} simulated s in {:.1} s of wall time",
        cfg.seconds_per_condition * cfg.winds_mps.len() as f64,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
