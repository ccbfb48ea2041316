//! `nfft replay --tlog FILE --vehicle FILE [--out DIR] [--json]`.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;

use super::assets::resolve;
use crate::estimate::config::EstimatorConfig;
use crate::model::Vehicle;
use crate::run::estimate_log::{csv_header, write_csv_row};
use crate::run::estimate_plots::{save_estimate_pngs, FigureContext};
use crate::run::events::{EventKind, IdentificationEvent};
use crate::run::replay::{replay_with, Clock, ClockGap, ReplayOptions, ReplayOutcome};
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
    /// Write the estimate log (estimates.csv, the columns of `nfft run --estimates-csv`) and
    /// PNG plots (eta.png, allocation.png, residual_force.png) into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object: {"events": [{motor, kind, time_boot_ms, effectiveness}],
    /// "failures": [{motor, onset_ms, identified_ms, cleared_ms, settled_eta,
    /// cleared_while_failing}], "ambiguities": [{from_ms, to_ms, candidates}], "alarms":
    /// [{from_ms, to_ms}] (the detection stage), ...}.
    #[arg(long)]
    pub json: bool,
    /// Ignore the log's ESC rpm telemetry: the paper's minimally-sensed estimator, from the
    /// vehicle's motion alone.
    #[arg(long)]
    pub no_rpm: bool,
    /// Replay even when the log's own parameters (FRAME_CLASS, motors, MOT_*) contradict
    /// --vehicle.
    #[arg(long)]
    pub force: bool,
}

pub fn main(args: ReplayArgs) -> anyhow::Result<()> {
    let vehicle = Vehicle::load(resolve(&args.vehicle))?;
    let mut est = match &args.estimator {
        Some(p) => EstimatorConfig::load(&resolve(p))?,
        None => EstimatorConfig::default(),
    };
    if args.no_rpm {
        est.rpm.enabled = false;
    }
    let opts = ReplayOptions {
        force: args.force,
        vehicle_path: args.vehicle.display().to_string(),
    };
    let out = replay_with(
        &args.tlog,
        &vehicle,
        est.clone(),
        PipelineConfig::default(),
        &opts,
    )
    .with_context(|| format!("replaying {}", args.tlog.display()))?;
    for m in &out.vehicle_mismatches {
        eprintln!("nfft replay: warning (--force): {m}");
    }
    if let Some(dir) = &args.out {
        write_outputs(dir, &out, &est)?;
    }
    if args.json {
        let v = serde_json::json!({
            "tlog": args.tlog.display().to_string(),
            "events": out.events,
            "records": out.records,
            "undecodable": out.undecodable,
            "other_sources": out.other_sources,
            "skipped_bytes": out.skipped_bytes,
            "gaps": out.gaps,
            "vehicle_mismatches": out.vehicle_mismatches,
            "mixer_updates": out.mixer_updates,
            "failures": out.failures,
            "ambiguities": out.ambiguities,
            "alarms": out.alarms,
            "uncontrollable": out.uncontrollable,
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
            println!("no failure identified");
        }
        for f in &out.failures {
            let settled = f
                .settled_eta
                .map_or("no settled estimate".to_string(), |e| {
                    format!("settled η̂ {e:.3}")
                });
            let cleared = f.cleared_ms.map_or("not cleared".to_string(), |c| {
                format!("cleared {:.3} s", c as f64 / 1000.0)
            });
            let again = if f.cleared_while_failing {
                ", reported healthy while still failing"
            } else {
                ""
            };
            println!(
                "motor {}: failure from {:.3} s, identified {:.3} s, {cleared}, {settled}{again}",
                f.motor,
                f.onset_ms as f64 / 1000.0,
                f.identified_ms as f64 / 1000.0
            );
        }
        for u in &out.uncontrollable {
            println!(
                "{:>10.3} s  motors {:?} lost: the allocation cannot fly it (on_uncontrollable: {})",
                u.time_boot_ms as f64 / 1000.0,
                u.motors,
                u.action
            );
        }
        for a in &out.ambiguities {
            println!(
                "{:>10.3} s to {:.3} s: ambiguous between motors {:?}",
                a.from_ms as f64 / 1000.0,
                a.to_ms as f64 / 1000.0,
                a.candidates
            );
        }
        for a in &out.alarms {
            println!(
                "{:>10.3} s to {:.3} s: the detection stage in alarm (an unexplained moment or thrust)",
                a.from_ms as f64 / 1000.0,
                a.to_ms as f64 / 1000.0,
            );
        }
        println!(
            "read {} records: {} undecodable, {} bytes skipped between records, {} from other \
             sources than the vehicle (companion, ground station) not replayed",
            out.records, out.undecodable, out.skipped_bytes, out.other_sources
        );
        for g in &out.gaps {
            println!("{}", gap_words(g));
        }
    }
    Ok(())
}

fn gap_words(g: &ClockGap) -> String {
    let step_s = (g.to_ms as f64 - g.from_ms as f64) / 1000.0;
    let what = match (g.clock, step_s < 0.0) {
        (Clock::Host, _) => "the logger's clock jumps",
        (Clock::Vehicle, true) => {
            "the vehicle's clock steps back (a reboot; the estimator starts afresh)"
        }
        (Clock::Vehicle, false) => "the vehicle's clock jumps",
    };
    format!(
        "gap at record {}: {what} by {step_s:+.3} s (from {} ms to {} ms)",
        g.record, g.from_ms, g.to_ms
    )
}

/// From each identification to the same motor's clearing (or the log's end), in seconds.
fn identified_spans_s(events: &[IdentificationEvent], end_ms: u64) -> Vec<(f64, f64)> {
    let s = |ms: u64| ms as f64 / 1000.0;
    events
        .iter()
        .enumerate()
        .filter(|(_, e)| e.kind == EventKind::Identified)
        .map(|(k, e)| {
            let cleared = events[k + 1..]
                .iter()
                .find(|c| c.motor == e.motor && c.kind == EventKind::Cleared)
                .map_or(end_ms, |c| c.time_boot_ms);
            (s(e.time_boot_ms), s(cleared))
        })
        .collect()
}

fn write_outputs(dir: &Path, out: &ReplayOutcome, est: &EstimatorConfig) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join("estimates.csv");
    let m = out.motor_count;
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
    );
    writeln!(f, "{}", csv_header(m))?;
    for row in &out.log {
        write_csv_row(&mut f, row, m)?;
    }
    f.flush()
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    let end_ms = out.log.last().map_or(0, |r| r.time_us / 1000);
    let ctx = FigureContext {
        motor_count: m,
        zeta: Some(est.effectiveness.zeta),
        xi: Some(est.effectiveness.xi),
        spans_s: identified_spans_s(&out.events, end_ms),
        true_force_ned_n: None,
    };
    for png in save_estimate_pngs(dir, "", "nfft replay", &out.log, &ctx)? {
        eprintln!("wrote {}", png.display());
    }
    Ok(())
}
