//! `nfft evaluate`: the paper's Table I and Figs. 5–7, and the Monte-Carlo campaign, flown
//! in-process through the bridge's pipeline (src/evaluate, docs/evaluate.md).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use super::assets::resolve;
use crate::estimate::config::EstimatorConfig;
use crate::evaluate::report::{json, markdown, write_csv, write_markdown};
use crate::evaluate::{evaluate, EvalSetup, EvaluationPlan};
use crate::model::Vehicle;

#[derive(clap::Args, Clone, Debug)]
pub struct EvaluateArgs {
    /// Where report.md, the PNG plots and the CSV files go.
    #[arg(long, default_value = "nfft-evaluate")]
    pub out: PathBuf,
    /// Print one JSON object (table1, mean_position_error_m, monte_carlo, ...).
    #[arg(long)]
    pub json: bool,
    /// The CI subset: the whole paper scenario, a smaller Monte-Carlo campaign.
    #[arg(long)]
    pub quick: bool,
    #[arg(long, default_value = "params/octocopter.toml")]
    pub vehicle: PathBuf,
    /// Estimator tuning (TOML); the shipped params/estimator.toml when absent.
    #[arg(long)]
    pub estimator: Option<PathBuf>,
    /// A trained φ (nfft-phi-v1 safetensors) in place of the estimator's basis, e.g.
    /// params/phi-octocopter-h6.safetensors.
    #[arg(long)]
    pub phi: Option<PathBuf>,
    /// Seed of the paper scenario's wind and sensor noise.
    #[arg(long, allow_hyphen_values = true, default_value_t = 1)]
    pub seed: u64,
    /// The pipeline's allocation rate limit, Hz (the bridge's default is 50; the paper's Lua 10).
    #[arg(long, allow_hyphen_values = true, value_parser = crate::cli::validate::f64_in(0.1, 400.0))]
    pub allocation_hz: Option<f64>,
    /// Estimate-to-script latency of mixer and feed-forward, ms.
    #[arg(long, allow_hyphen_values = true, value_parser = crate::cli::validate::f64_in(0.0, 1000.0))]
    pub latency_ms: Option<f64>,
    /// Worker threads (default: every core).
    #[arg(long, allow_hyphen_values = true, value_parser = crate::cli::validate::count_in(1, 1024))]
    pub jobs: Option<usize>,
}

fn setup(args: &EvaluateArgs) -> anyhow::Result<EvalSetup> {
    let mut setup = EvalSetup::shipped()?;
    if args.vehicle.as_path() != std::path::Path::new("params/octocopter.toml") {
        setup.vehicle = Vehicle::load(resolve(&args.vehicle))?;
    }
    if let Some(p) = &args.estimator {
        setup.estimator = EstimatorConfig::load(&resolve(p))?;
    }
    super::demo::apply_phi(&mut setup.estimator, args.phi.as_deref());
    if let Some(hz) = args.allocation_hz {
        setup.pipeline.allocation_rate_hz = hz;
    }
    if let Some(ms) = args.latency_ms {
        setup.uplink.latency_ms = ms;
    }
    Ok(setup)
}

fn command_line(args: &EvaluateArgs) -> String {
    let mut c = String::from("cargo run --release -- evaluate");
    if args.quick {
        c.push_str(" --quick");
    }
    if let Some(p) = &args.phi {
        c.push_str(&format!(" --phi {}", p.display()));
    }
    if args.seed != 1 {
        c.push_str(&format!(" --seed {}", args.seed));
    }
    c.push_str(&format!(" --out {}", args.out.display()));
    c
}

pub fn main(args: EvaluateArgs) -> anyhow::Result<()> {
    let setup = setup(&args)?;
    let mut plan = if args.quick {
        EvaluationPlan::quick()
    } else {
        EvaluationPlan::full()
    };
    plan.scenario.seed = args.seed;
    let n = plan.flight_count(setup.vehicle.motor_count());
    let bar = if args.json || !std::io::stderr().is_terminal() {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::with_draw_target(Some(n as u64), ProgressDrawTarget::stderr());
        if let Ok(style) =
            ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} flights {msg}")
        {
            b.set_style(style.progress_chars("=> "));
        }
        b
    };
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(j) = args.jobs {
        pool = pool.num_threads(j);
    }
    let pool = pool.build().context("starting the worker threads")?;
    let t0 = Instant::now();
    let ev = pool.install(|| evaluate(&setup, &plan, &|| bar.inc(1)))?;
    let wall_s = t0.elapsed().as_secs_f64();
    bar.finish_and_clear();

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create the output folder", args.out.display()))?;
    write_csv(&ev, &args.out)?;
    let plots = crate::evaluate::plots::write_all(&ev, &args.out)?;
    write_markdown(
        &args.out,
        &markdown(&ev, &command_line(&args), wall_s, &plots),
    )?;
    if args.json {
        println!("{}", json(&ev));
    } else {
        let acc = crate::evaluate::Acceptance::of(&ev);
        println!(
            "nfft evaluate: {n} flights in {wall_s:.1} s; report in {}",
            args.out.join("report.md").display()
        );
        for (what, measured, bound, holds) in acc.checks() {
            println!(
                "  {what}: {measured} (wanted {bound}){}",
                if holds { "" } else { "  <- does not hold" }
            );
        }
    }
    Ok(())
}
