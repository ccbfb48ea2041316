use clap::{Parser, Subcommand};

/// Neural-Fly for Fault Tolerance: keeps a multirotor flying when a motor fails.
#[derive(Parser)]
#[command(name = "nfft", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the embedded simulated vehicle over MAVLink, as ArduPilot SITL does.
    Sim(nfft::cli::sim::SimArgs),
    /// Run the bridge against a flight controller (serial, UDP or TCP).
    Run(nfft::cli::run::RunArgs),
    /// Fail a motor on purpose, for a bounded time (the failure-injection script, or SIM_ENGINE_* with --sim).
    Inject(nfft::cli::inject::InjectArgs),
    /// Fly the paper's experiment on the embedded vehicle, with and without the bridge.
    Demo(nfft::cli::demo::DemoArgs),
    /// Reproduce the paper's Table I and Figs. 5–7 in simulation, plus a Monte-Carlo campaign.
    Evaluate(nfft::cli::evaluate::EvaluateArgs),
    /// Re-run the estimator offline on a recorded .tlog and report what it identified.
    Replay(nfft::cli::replay::ReplayArgs),
    /// Fly the embedded vehicle on random trajectories at several winds, writing training data for `nfft train`.
    Record(nfft::cli::record::RecordArgs),
    /// Train Neural-Fly's basis φ (DAIML) from flight logs; needs `--features train`.
    Train(nfft::cli::train::TrainArgs),
    /// Time every hot path.
    Bench {
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Sim(args) => nfft::cli::sim::main(args),
        Command::Demo(args) => nfft::cli::demo::main(args),
        Command::Run(args) => nfft::cli::run::main(args),
        Command::Inject(args) => nfft::cli::inject::main(args),
        Command::Replay(args) => nfft::cli::replay::main(args),
        Command::Record(args) => nfft::cli::record::main(args),
        Command::Train(args) => nfft::cli::train::main(args),
        Command::Evaluate(args) => nfft::cli::evaluate::main(args),
        Command::Bench { json } => {
            let report = nfft::bench::run_all();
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
