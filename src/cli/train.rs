//! `nfft train`: DAIML training of Neural-Fly's φ from flight logs (docs/learn.md). The
//! training itself needs the `train` cargo feature (candle); without it the command says so.

use std::path::PathBuf;

#[derive(clap::Args, Clone, Debug)]
pub struct TrainArgs {
    /// Training flights (.tlog or telemetry .csv); each file, or each CSV `condition`, is one condition.
    #[arg(long, num_args = 1.., required = true)]
    pub data: Vec<PathBuf>,
    /// Held-out flights for early stopping (default: the last 15 % of each training condition).
    #[arg(long, num_args = 1..)]
    pub validate: Vec<PathBuf>,
    /// Held-out flights scored after training (the table of docs/learn.md).
    #[arg(long, num_args = 1..)]
    pub test: Vec<PathBuf>,
    /// Vehicle file.
    #[arg(long, default_value = "params/octocopter.toml")]
    pub vehicle: PathBuf,
    /// Estimator config whose residual filters and ζ label and screen the data.
    #[arg(long)]
    pub estimator: Option<PathBuf>,
    /// The weights file to write (nfft-phi-v1); the loss curves go beside it.
    #[arg(long, default_value = "phi.safetensors")]
    pub out: PathBuf,
    /// Basis functions including the constant.
    #[arg(long, allow_hyphen_values = true, default_value_t = 3, value_parser = crate::cli::validate::count_in(1, 256))]
    pub h: usize,
    /// φ's inputs, in order (docs/estimator.md §3).
    #[arg(long, default_value = "v_ned,q_wxyz,pwm_div_1000")]
    pub layout: String,
    /// Frame of the force φᵀa predicts: ned or body.
    #[arg(long, default_value = "ned")]
    pub frame: String,
    #[arg(long, allow_hyphen_values = true, default_value_t = 1000, value_parser = crate::cli::validate::count_in(1, 10_000_000))]
    pub epochs: usize,
    /// Stop when validation has not improved for this many epochs.
    #[arg(long, allow_hyphen_values = true, default_value_t = 300, value_parser = crate::cli::validate::count_in(1, 10_000_000))]
    pub patience: usize,
    #[arg(long, allow_hyphen_values = true, default_value_t = 1)]
    pub seed: u64,
    /// Rows per second taken from each flight.
    #[arg(long, allow_hyphen_values = true, default_value_t = 50.0, value_parser = crate::cli::validate::f64_above(0.0, 10_000.0))]
    pub sample_hz: f64,
    /// Weight of the adversarial term.
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.01, value_parser = crate::cli::validate::f64_in(0.0, 1000.0))]
    pub alpha: f64,
    /// Adam learning rate of φ and of the discriminator.
    #[arg(long, allow_hyphen_values = true, default_value_t = 5e-4, value_parser = crate::cli::validate::f64_above(0.0, 1.0))]
    pub lr: f64,
    #[arg(long, allow_hyphen_values = true, default_value_t = 32, value_parser = crate::cli::validate::count_in(1, 1_000_000))]
    pub k_shot: usize,
    #[arg(long, allow_hyphen_values = true, default_value_t = 256, value_parser = crate::cli::validate::count_in(1, 1_000_000))]
    pub batch: usize,
    /// Print the scores as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

#[cfg(not(feature = "train"))]
pub fn main(_args: TrainArgs) -> anyhow::Result<()> {
    anyhow::bail!(
        "nfft train: this binary was built without the `train` feature (DAIML needs candle); \
         build it with `cargo run --release --features train -- train ...`"
    )
}

#[cfg(feature = "train")]
pub fn main(args: TrainArgs) -> anyhow::Result<()> {
    use crate::learn::evaluate;
    let job = job(&args)?;
    let report = crate::learn::train_run::run(&job)?;
    if args.json {
        let scores: Vec<_> = report
            .scores
            .iter()
            .map(|c| {
                serde_json::json!({
                    "condition": c.name, "rows": c.rows, "zero_mse_n2": c.zero_mse,
                    "mean_mse_n2": c.mean_mse, "drag_mse_n2": c.drag_mse, "phi_mse_n2": c.phi_mse,
                })
            })
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "weights": report.weights, "train_rows": report.train_rows,
                "epochs_run": report.epochs_run, "best_epoch": report.best_epoch,
                "best_validation_mse_n2": report.best_val_mse, "train_seconds": report.train_seconds,
                "scores": scores,
            })
        );
    } else {
        println!(
            "nfft train: {} rows, {} epochs in {:.1} s, best epoch {} (validation MSE {:.3} N²)",
            report.train_rows,
            report.epochs_run,
            report.train_seconds,
            report.best_epoch,
            report.best_val_mse
        );
        println!(
            "weights: {}   loss curves: {}, {}",
            report.weights.display(),
            report.loss_csv.display(),
            report.loss_png.display()
        );
        print!("{}", evaluate::table(&report.scores));
    }
    Ok(())
}

#[cfg(feature = "train")]
fn job(args: &TrainArgs) -> anyhow::Result<crate::learn::train_run::TrainJob> {
    use super::assets::resolve;
    use crate::estimate::basis::ForceFrame;
    use crate::estimate::config::EstimatorConfig;
    use crate::learn::daiml::DaimlConfig;
    use crate::learn::dataset::LoadOptions;

    let vehicle = crate::model::Vehicle::load(resolve(&args.vehicle))?;
    let estimator = match &args.estimator {
        Some(p) => EstimatorConfig::load(p)?,
        None => EstimatorConfig::default(),
    };
    let frame = match args.frame.as_str() {
        "ned" => ForceFrame::Ned,
        "body" => ForceFrame::Body,
        other => anyhow::bail!("--frame: expected ned or body, got {other}"),
    };
    Ok(crate::learn::train_run::TrainJob {
        data: args.data.clone(),
        validate: args.validate.clone(),
        test: args.test.clone(),
        vehicle,
        load: LoadOptions {
            sample_hz: args.sample_hz,
            estimator,
            ..LoadOptions::default()
        },
        layout: args.layout.clone(),
        frame,
        daiml: DaimlConfig {
            h: args.h,
            epochs: args.epochs,
            patience: args.patience,
            seed: args.seed,
            alpha: args.alpha,
            lr_phi: args.lr,
            lr_disc: args.lr,
            k_shot: args.k_shot,
            batch: args.batch,
            ..DaimlConfig::default()
        },
        out: args.out.clone(),
        progress: !args.json,
    })
}
