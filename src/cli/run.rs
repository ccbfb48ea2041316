//! `nfft run`: the bridge against a flight controller (a Cube, ArduPilot SITL or `nfft sim`).

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use tokio::sync::watch;

use super::assets::resolve;
use super::link_args::LinkArgs;
use crate::estimate::config::EstimatorConfig;
use crate::link::VehicleRequirements;
use crate::model::Vehicle;
use crate::run::bridge::{eta_text, run_bridge, BridgeConfig, BridgeReport};
use crate::run::PipelineConfig;

#[derive(clap::Args, Clone, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub link: LinkArgs,
    /// The vehicle file whose geometry and motor map the flight controller must match.
    #[arg(long, default_value = "params/octocopter.toml")]
    pub vehicle: PathBuf,
    /// Estimator tuning (TOML); the built-in defaults (params/estimator.toml) when absent.
    #[arg(long)]
    pub estimator: Option<PathBuf>,
    /// Estimate, allocate and report, but send nothing that changes the vehicle. Allowed on
    /// any frame class: the way to fly the bridge first.
    #[arg(long)]
    pub shadow: bool,
    /// Write the estimates here as CSV, one row per 20 ms.
    #[arg(long)]
    pub estimates_csv: Option<PathBuf>,
}

pub fn main(args: RunArgs) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(run(args))
}

async fn run(args: RunArgs) -> anyhow::Result<()> {
    let vehicle_path = resolve(&args.vehicle);
    let vehicle = Vehicle::load(&vehicle_path)?;
    let estimator = match &args.estimator {
        Some(p) => EstimatorConfig::load(&resolve(p))?,
        None => EstimatorConfig::default(),
    };
    let requirements = VehicleRequirements::for_vehicle(
        &vehicle,
        &vehicle_path.display().to_string(),
        args.shadow,
    );
    let cfg = BridgeConfig {
        link: args.link.link_config()?,
        telemetry: args.link.telemetry_config()?,
        vehicle,
        estimator,
        pipeline: PipelineConfig::default(),
        uplink: Default::default(),
        shadow: args.shadow,
        requirements,
    };
    let (stop_tx, stop_rx) = watch::channel(false);
    let (report_tx, mut report_rx) = watch::channel(BridgeReport::default());
    tokio::spawn(async move {
        wait_for_shutdown_signal().await;
        eprintln!("\nnfft run: stopping: restoring the nominal mixer");
        let _ = stop_tx.send(true);
    });
    let mut csv = match &args.estimates_csv {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    let bridge = tokio::spawn(run_bridge(cfg, stop_rx, report_tx));
    let mut seen_events = 0;
    let mut last_time_us = 0;
    while report_rx.changed().await.is_ok() {
        let r = report_rx.borrow_and_update().clone();
        for e in &r.events[seen_events..] {
            eprintln!(
                "nfft run: {:>9.3} s motor {} {:?} (η̂ {:.2})",
                e.time_boot_ms as f64 / 1000.0,
                e.motor,
                e.kind,
                e.effectiveness
            );
        }
        seen_events = r.events.len();
        if let (Some(f), Some(e)) = (csv.as_mut(), r.latest) {
            if e.time_us >= last_time_us + 20_000 {
                last_time_us = e.time_us;
                let m = e.motor_count;
                let eta: Vec<String> = e.eta_raw[..m].iter().map(|v| format!("{v:.4}")).collect();
                let fo = e.residual_force_ned_n;
                writeln!(
                    f,
                    "{},{},{:.3},{:.3},{:.3}",
                    e.time_us / 1000,
                    eta.join(","),
                    fo.x,
                    fo.y,
                    fo.z
                )?;
            }
        }
        if let Some(e) = r.latest {
            eprint!(
                "\rnfft run: {:?} {:>9.1} s η̂ [{}] mixers {} acked {}   ",
                r.link.state,
                e.time_us as f64 * 1e-6,
                eta_text(&e.eta_raw, e.motor_count),
                r.mixers_computed,
                r.uplink.acks_applied
            );
        }
    }
    let report = bridge.await.context("the bridge task")??;
    eprintln!(
        "\nnfft run: stopped; {} estimates, {} failure events, uplink {:?}",
        report.estimates,
        report.events.len(),
        report.uplink
    );
    Ok(())
}

async fn wait_for_shutdown_signal() {
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(_) => {
                    let _ = tokio::signal::ctrl_c().await;
                    return;
                }
            };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
