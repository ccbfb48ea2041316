//! `nfft run`: the bridge against a flight controller (a Cube, ArduPilot SITL or `nfft sim`).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use tokio::sync::watch;

use super::assets::resolve;
use super::link_args::LinkArgs;
use crate::estimate::config::EstimatorConfig;
use crate::link::preflight::CompanionIds;
use crate::link::VehicleRequirements;
use crate::model::Vehicle;
use crate::run::bridge::{eta_text, run_bridge_logged, BridgeConfig, BridgeReport};
use crate::run::estimate_log::{self, EstimateLogConfig, EstimateLogger};
use crate::run::PipelineConfig;

/// A status line this often when stderr is not a terminal.
const STATUS_EVERY: Duration = Duration::from_secs(10);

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
    /// Ignore ESC rpm telemetry (ESCs whose telemetry is untrustworthy): identify from the
    /// vehicle's motion alone, the paper's minimally-sensed estimator.
    #[arg(long)]
    pub no_rpm: bool,
    /// Estimate, allocate and report, but send nothing that changes the vehicle. Allowed on
    /// any frame class: the way to fly the bridge first.
    #[arg(long)]
    pub shadow: bool,
    /// Most mixer tables per second; the allocation runs when the estimate changes.
    #[arg(long, allow_hyphen_values = true, default_value_t = 50.0, value_parser = parse_rate_hz)]
    pub allocation_hz: f64,
    /// Write the estimate log here as CSV: η̂ raw and shaped, φâ, the mixer in effect, the
    /// allocation's decision and the update timings (columns: docs/bridge.md).
    #[arg(long)]
    pub estimates_csv: Option<PathBuf>,
    /// Rows per second of vehicle time in the estimate log (0: every estimate). A row where the
    /// allocation did something is always written.
    #[arg(long, allow_hyphen_values = true, default_value_t = crate::run::estimate_log::DEFAULT_RATE_HZ, value_parser = crate::cli::validate::f64_in(0.0, 10_000.0))]
    pub estimates_hz: f64,
    /// Seconds to wait for each step of the vehicle's readiness (its HEARTBEAT, parameters,
    /// the scripts' parameters, the mixer script's first channel ack), at the start and after
    /// a loss or reboot; 0 waits for ever. A vehicle set up wrong is refused at once.
    /// At most a day: a longer wait is meant as "for ever", which 0 says.
    #[arg(long, allow_hyphen_values = true, default_value_t = 60.0, value_parser = crate::cli::validate::f64_in(0.0, 86_400.0))]
    pub ready_timeout_s: f64,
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
    let mut estimator = match &args.estimator {
        Some(p) => EstimatorConfig::load(&resolve(p))?,
        None => EstimatorConfig::default(),
    };
    if args.no_rpm {
        estimator.rpm.enabled = false;
    }
    let requirements = VehicleRequirements {
        companion: Some(CompanionIds {
            system: args.link.sysid,
            component: args.link.compid,
            vehicle_system: args.link.target_system,
        }),
        ..VehicleRequirements::for_vehicle(
            &vehicle,
            &vehicle_path.display().to_string(),
            args.shadow,
        )
    };
    let motor_count = vehicle.motor_count();
    let cfg = BridgeConfig {
        link: args.link.link_config()?,
        telemetry: args.link.telemetry_config()?,
        vehicle,
        estimator,
        pipeline: PipelineConfig {
            allocation_rate_hz: args.allocation_hz,
            ..PipelineConfig::default()
        },
        uplink: Default::default(),
        shadow: args.shadow,
        requirements,
        ready_timeout: (args.ready_timeout_s > 0.0)
            .then(|| Duration::from_secs_f64(args.ready_timeout_s)),
    };
    let (stop_tx, stop_rx) = watch::channel(false);
    let (report_tx, mut report_rx) = watch::channel(BridgeReport::default());
    tokio::spawn(async move {
        wait_for_shutdown_signal().await;
        eprintln!("\nnfft run: stopping: restoring the nominal mixer");
        let _ = stop_tx.send(true);
    });
    let (log_handle, log_task) = match &args.estimates_csv {
        Some(p) => {
            let (handle, logger) = EstimateLogger::new(EstimateLogConfig {
                rate_hz: args.estimates_hz,
                ..EstimateLogConfig::csv(p, motor_count)
            })?;
            (Some(handle), Some(logger.spawn()))
        }
        None => (None, None),
    };
    let shadow = args.shadow;
    let bridge = tokio::spawn(run_bridge_logged(cfg, log_handle, stop_rx, report_tx));
    // On a terminal one status line rewritten in place; elsewhere (a file, journalctl) no
    // carriage returns: one line per event and a status line every STATUS_EVERY of wall time.
    let terminal = std::io::stderr().is_terminal();
    let status_every = if terminal {
        Duration::from_millis(100)
    } else {
        STATUS_EVERY
    };
    let mut last_status: Option<Instant> = None;
    let mut status_shown = false;
    let mut seen_events = 0;
    let mut seen_uncontrollable = 0;
    let mut seen_notes = 0;
    let mut seen_applied = 0;
    // The vehicle starts on its nominal mixer.
    let mut last_nominal: Option<bool> = Some(true);
    while report_rx.changed().await.is_ok() {
        let r = report_rx.borrow_and_update().clone();
        for n in r.notes.iter().skip(seen_notes) {
            if terminal && status_shown {
                eprint!("\r\x1b[2K");
                status_shown = false;
            }
            eprintln!("nfft run: {}", n.text);
        }
        seen_notes = seen_notes.max(r.notes.len());
        for e in r.events.iter().skip(seen_events) {
            if terminal && status_shown {
                eprint!("\r\x1b[2K");
                status_shown = false;
            }
            eprintln!(
                "nfft run: {:>9.3} s motor {} {:?} (η̂ {:.2}), confirmed at {:.3} s",
                e.time_boot_ms as f64 / 1000.0,
                e.motor,
                e.kind,
                e.effectiveness,
                e.confirmed_ms as f64 / 1000.0
            );
        }
        seen_events = r.events.len();
        for u in r.uncontrollable.iter().skip(seen_uncontrollable) {
            if terminal && status_shown {
                eprint!("\r\x1b[2K");
                status_shown = false;
            }
            let motors: Vec<String> = u.motor_numbers().iter().map(|m| m.to_string()).collect();
            eprintln!(
                "nfft run: {:>9.3} s motor {} lost, cannot fly it: {}{}",
                u.time_us as f64 * 1e-6,
                motors.join("+"),
                u.action.name(),
                if shadow { " (shadow: not sent)" } else { "" }
            );
        }
        seen_uncontrollable = r.uncontrollable.len();
        // Trim updates re-send the failure table often; the switches are what an operator reads.
        for a in r.applied.iter().skip(seen_applied) {
            if last_nominal.replace(a.nominal) == Some(a.nominal) {
                continue;
            }
            if terminal && status_shown {
                eprint!("\r\x1b[2K");
                status_shown = false;
            }
            eprintln!(
                "nfft run: {:>9.3} s the vehicle acked the {} mixer",
                a.time_boot_ms as f64 / 1000.0,
                if a.nominal { "nominal" } else { "failure" }
            );
        }
        seen_applied = r.applied.len();
        let due = last_status.is_none_or(|t| t.elapsed() >= status_every);
        if let (Some(e), true) = (r.latest, due) {
            last_status = Some(Instant::now());
            let line = format!(
                "nfft run: {:?} {:>9.1} s η̂ [{}] mixers {} acked {}",
                r.link.state,
                e.time_us as f64 * 1e-6,
                eta_text(&e.eta_raw, e.motor_count),
                r.mixers_computed,
                r.uplink.acks_applied
            );
            if terminal {
                eprint!("\r\x1b[2K{line}");
                status_shown = true;
            } else {
                eprintln!("{line}");
            }
        }
    }
    if status_shown {
        eprintln!();
    }
    let report = bridge.await.context("the bridge task")??;
    if let (Some(task), Some(path)) = (log_task, &args.estimates_csv) {
        let summary = estimate_log::finish(task).await?;
        eprintln!(
            "nfft run: estimate log {}",
            estimate_log::describe(path, &summary)
        );
    }
    eprintln!(
        "nfft run: stopped; {} estimates, {} failure events, {} allocation timeouts",
        report.estimates,
        report.events.len(),
        report.allocation_timeouts,
    );
    eprintln!(
        "nfft run: {}",
        crate::run::link_summary::describe_uplink(&report.uplink)
    );
    eprintln!(
        "nfft run: {}",
        crate::run::link_summary::describe(
            &report.link,
            &report.telemetry_total,
            crate::run::link_summary::Unused {
                lagged: report.telemetry_lagged_total,
                stale: report.stale_samples,
            }
        )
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

fn parse_rate_hz(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && (0.1..=400.0).contains(&v) => Ok(v),
        Ok(v) => Err(format!("{v} Hz is outside 0.1..400")),
        Err(e) => Err(format!("not a number: {e}")),
    }
}
