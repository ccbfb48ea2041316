//! One `nfft train` run: load the flights, fit the normalisation, run DAIML, write the
//! weights file, load it back through the estimator's own loader and score it.

use std::collections::BTreeMap;
use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::daiml::{self, DaimlConfig, EpochLog, TrainSet};
use super::dataset::{self, Condition, LoadOptions};
use super::evaluate::{self, ConditionScore};
use super::features::{InputLayout, Normalisation};
use super::loss_curves;
use super::weights::{self, PhiMetadata};
use crate::estimate::basis::{DragBasis, ForceFrame, MlpBasis};
use crate::model::Vehicle;

#[derive(Clone, Debug)]
pub struct TrainJob {
    pub data: Vec<PathBuf>,
    pub validate: Vec<PathBuf>,
    pub test: Vec<PathBuf>,
    pub vehicle: Vehicle,
    pub load: LoadOptions,
    pub layout: String,
    pub frame: ForceFrame,
    pub daiml: DaimlConfig,
    pub out: PathBuf,
    /// Print a progress line on stderr.
    pub progress: bool,
}

#[derive(Clone, Debug)]
pub struct TrainReport {
    pub weights: PathBuf,
    pub loss_csv: PathBuf,
    pub loss_png: PathBuf,
    pub train_rows: usize,
    pub epochs_run: usize,
    pub best_epoch: usize,
    pub best_val_mse: f64,
    pub train_seconds: f64,
    pub log: Vec<EpochLog>,
    /// The test flights (or, without any, the validation sets), scored.
    pub scores: Vec<ConditionScore>,
}

/// The last `fraction` of a condition's rows in time, as a validation condition of its own.
fn split_tail(c: &mut Condition, fraction: f64) -> Condition {
    let n = c.rows.len();
    let keep = n - ((n as f64 * fraction) as usize).min(n.saturating_sub(1));
    let tail = c.rows.split_off(keep);
    Condition {
        name: format!("{} (last {:.0} %)", c.name, fraction * 100.0),
        file: c.file.clone(),
        rows: tail,
        excluded_failure: 0,
    }
}

fn to_set(
    c: &Condition,
    layout: &InputLayout,
    norm: &Normalisation,
    frame: ForceFrame,
) -> TrainSet {
    let mut x = layout.matrix(&c.rows);
    norm.apply(&mut x);
    let y = evaluate::labels(&c.rows, frame);
    // DMatrix is column-major; the trainer takes row-major.
    let y = y.transpose().as_slice().to_vec();
    TrainSet {
        name: c.name.clone(),
        x,
        y,
    }
}

fn paths(p: &[PathBuf]) -> String {
    p.iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(",")
}

pub fn run(job: &TrainJob) -> anyhow::Result<TrainReport> {
    let m = job.vehicle.motor_count();
    let layout = InputLayout::parse(&job.layout, m)?;
    let mut train = dataset::load_all(&job.data, &job.vehicle, &job.load)?;
    let mut validation = dataset::load_all(&job.validate, &job.vehicle, &job.load)?;
    if validation.is_empty() {
        validation = train.iter_mut().map(|c| split_tail(c, 0.15)).collect();
    }
    let test = dataset::load_all(&job.test, &job.vehicle, &job.load)?;
    let train_rows: usize = train.iter().map(|c| c.rows.len()).sum();

    let all: Vec<_> = train.iter().flat_map(|c| c.rows.iter().copied()).collect();
    let norm = Normalisation::fit(&layout.matrix(&all), layout.width());
    let sets: Vec<TrainSet> = train
        .iter()
        .map(|c| to_set(c, &layout, &norm, job.frame))
        .collect();
    let val_sets: Vec<TrainSet> = validation
        .iter()
        .map(|c| to_set(c, &layout, &norm, job.frame))
        .collect();

    let started = Instant::now();
    let epochs = job.daiml.epochs;
    // A progress bar on a terminal; in a log, one line per 100 epochs.
    let tty = std::io::stderr().is_terminal();
    let bar = if job.progress && tty {
        let b = ProgressBar::with_draw_target(Some(epochs as u64), ProgressDrawTarget::stderr());
        if let Ok(style) =
            ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} epochs {msg}")
        {
            b.set_style(style.progress_chars("=> "));
        }
        b
    } else {
        ProgressBar::hidden()
    };
    let trained = daiml::train(&sets, &val_sets, layout.width(), &job.daiml, |e| {
        let v = e
            .val_mse
            .map(|v| format!("{v:.3}"))
            .unwrap_or_else(|| "-".into());
        let line = format!(
            "train MSE {:.3} N², disc CE {:.3}, val MSE {v} N²",
            e.train_mse, e.disc_ce
        );
        if job.progress && !tty && e.epoch % 100 == 0 {
            eprintln!("nfft train: epoch {}/{epochs}: {line}", e.epoch);
        }
        bar.set_position(e.epoch as u64);
        if e.val_mse.is_some() {
            bar.set_message(line);
        }
    });
    bar.finish_and_clear();
    let trained = trained?;
    let train_seconds = started.elapsed().as_secs_f64();

    let cfg = &job.daiml;
    let mut extra = BTreeMap::new();
    extra.insert("data_files".into(), paths(&job.data));
    extra.insert("validation_files".into(), paths(&job.validate));
    extra.insert("seed".into(), cfg.seed.to_string());
    extra.insert(
        "hyperparameters".into(),
        format!(
            "hidden={:?} disc_hidden={} k_shot={} batch={} alpha={} lr_phi={} lr_disc={} disc_prob={} a_max={} spectral_max={} epochs={} patience={} adapt_fraction={:.4} sample_hz={}",
            cfg.hidden, cfg.disc_hidden, cfg.k_shot, cfg.batch, cfg.alpha, cfg.lr_phi, cfg.lr_disc,
            cfg.disc_prob, cfg.a_max, cfg.spectral_max, cfg.epochs, cfg.patience, cfg.adapt_fraction,
            job.load.sample_hz
        ),
    );
    extra.insert("best_epoch".into(), trained.best_epoch.to_string());
    extra.insert(
        "best_validation_mse_n2".into(),
        format!("{}", trained.best_val_mse),
    );
    extra.insert("trainer".into(), "nfft train (DAIML, docs/learn.md)".into());
    let meta = PhiMetadata {
        input_layout: layout.text.clone(),
        motor_count: m,
        h: cfg.h,
        output_frame: match job.frame {
            ForceFrame::Ned => "ned",
            ForceFrame::Body => "body",
        },
        input_mean: norm.mean.clone(),
        input_std: norm.std.clone(),
        extra,
    };
    weights::write(&job.out, &trained.layers, &meta)?;
    let loss_csv = sibling(&job.out, "loss.csv");
    loss_curves::write_csv(&loss_csv, &trained.log)?;
    let loss_png = sibling(&job.out, "loss.png");
    loss_curves::write_png(&loss_png, &trained.log, sets.len())?;

    // Scored with the file as the estimator loads it.
    let mut phi = MlpBasis::load(&job.out, m)?;
    let mut drag = DragBasis::default();
    let scored = if test.is_empty() { &validation } else { &test };
    let scores = evaluate::score(scored, &mut drag, &mut phi);
    Ok(TrainReport {
        weights: job.out.clone(),
        loss_csv,
        loss_png,
        train_rows,
        epochs_run: trained.log.last().map_or(0, |e| e.epoch),
        best_epoch: trained.best_epoch,
        best_val_mse: trained.best_val_mse,
        train_seconds,
        log: trained.log,
        scores,
    })
}

/// `phi.safetensors` → `phi.<suffix>`.
pub fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "phi".into());
    path.with_file_name(format!("{stem}.{suffix}"))
}
