//! `nfft replay --tlog FILE --vehicle FILE [--out DIR] [--json]`.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;

use super::assets::resolve;
use crate::estimate::config::EstimatorConfig;
use crate::model::Vehicle;
use crate::run::events::EventKind;
use crate::run::replay::replay;
use crate::run::PipelineConfig;

#[derive(clap::Args, Clone, Debug)]
pub struct ReplayArgs {
    #[arg(long)]
    pub tlog: PathBuf,
    #[arg(long, default_value = "params/octocopter.toml")]
    pub vehicle: PathBuf,
    /// Estimator tuning (TOML); the built-in defaults when absent.
    #[arg(long)]
    pub estimator: Option<PathBuf>,
    /// Write the estimate history here as CSV (estimates.csv).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object: {"events": [{motor, kind, time_boot_ms, effectiveness}], ...}.
    #[arg(long)]
    pub json: bool,
}

pub fn main(args: ReplayArgs) -> anyhow::Result<()> {
    let vehicle = Vehicle::load(resolve(&args.vehicle))?;
    let est = match &args.estimator {
        Some(p) => EstimatorConfig::load(&resolve(p))?,
        None => EstimatorConfig::default(),
    };
    let out = replay(&args.tlog, &vehicle, est, PipelineConfig::default())
        .with_context(|| format!("replaying {}", args.tlog.display()))?;
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join("estimates.csv");
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        let m = out.motor_count;
        let header: Vec<String> = (1..=m)
            .map(|i| format!("eta_raw_{i}"))
            .chain((1..=m).map(|i| format!("eta_{i}")))
            .collect();
        writeln!(
            f,
            "time_boot_ms,flying,{},force_n_n,force_e_n,force_d_n",
            header.join(",")
        )?;
        for r in &out.history {
            let cols: Vec<String> = r.eta_raw[..m]
                .iter()
                .chain(&r.eta[..m])
                .map(|v| format!("{v:.4}"))
                .collect();
            let [fx, fy, fz] = r.residual_force_ned_n;
            writeln!(
                f,
                "{},{},{},{fx:.3},{fy:.3},{fz:.3}",
                r.time_boot_ms,
                u8::from(r.armed),
                cols.join(",")
            )?;
        }
        eprintln!("wrote {}", path.display());
    }
    if args.json {
        let v = serde_json::json!({
            "tlog": args.tlog.display().to_string(),
            "events": out.events,
            "records": out.records,
            "undecodable": out.undecodable,
            "mixer_updates": out.mixer_updates,
        });
        println!("{v}");
    } else {
        for e in &out.events {
            let what = match e.kind {
                EventKind::Identified => "identified",
                EventKind::Cleared => "cleared",
            };
            println!(
                "{:>10.3} s  motor {:>2} {what:<10} η̂ {:.2}",
                e.time_boot_ms as f64 / 1000.0,
                e.motor,
                e.effectiveness
            );
        }
        if out.events.is_empty() {
            println!("no failure identified in {} records", out.records);
        }
    }
    Ok(())
}
