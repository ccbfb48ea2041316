//! The subcommands: each parses its arguments and calls into the library.
//!
//! The command line itself lives here rather than in main.rs so tests can walk clap's own
//! argument list (`Cli::command()`) and cover every argument a subcommand gains.

pub mod assets;
pub mod demo;
pub mod evaluate;
pub mod inject;
pub mod link_args;
pub mod record;
pub mod replay;
pub mod run;
pub mod sim;
pub mod train;
pub mod validate;

use clap::{Parser, Subcommand};

/// Neural-Fly for Fault Tolerance: keeps a multirotor flying when a motor fails.
#[derive(Parser)]
#[command(name = "nfft", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Serve the embedded simulated vehicle over MAVLink, as ArduPilot SITL does.
    Sim(sim::SimArgs),
    /// Run the bridge against a flight controller (serial, UDP or TCP).
    Run(run::RunArgs),
    /// Fail a motor on purpose, for a bounded time (the failure-injection script, or SIM_ENGINE_* with --sim).
    Inject(inject::InjectArgs),
    /// Fly the paper's experiment on the embedded vehicle, with and without the bridge.
    Demo(demo::DemoArgs),
    /// Reproduce the paper's Table I and Figs. 5–7 in simulation, plus a Monte-Carlo campaign.
    Evaluate(evaluate::EvaluateArgs),
    /// Re-run the estimator offline on a recorded .tlog and report what it identified.
    Replay(replay::ReplayArgs),
    /// Fly the embedded vehicle on random trajectories at several winds, writing training data for `nfft train`.
    Record(record::RecordArgs),
    /// Train Neural-Fly's basis φ (DAIML) from flight logs; needs `--features train`.
    Train(train::TrainArgs),
    /// Time every hot path.
    Bench {
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
}

pub fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Sim(args) => sim::main(args),
        Command::Demo(args) => demo::main(args),
        Command::Run(args) => run::main(args),
        Command::Inject(args) => inject::main(args),
        Command::Replay(args) => replay::main(args),
        Command::Record(args) => record::main(args),
        Command::Train(args) => train::main(args),
        Command::Evaluate(args) => evaluate::main(args),
        Command::Bench { json } => {
            let report = crate::bench::run_all();
            if json {
                println!("{}", serde_json::Value::Object(report.values));
            } else {
                for (k, v) in &report.values {
                    println!("{k:32} {v}");
                }
            }
            Ok(())
        }
    }
}
