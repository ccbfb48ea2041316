//! The loss curves of a training run, as CSV (epoch, train_mse_n2, disc_ce, val_mse_n2) and
//! as a PNG through `nfft::plot`.

use std::io::Write;
use std::path::Path;

use super::daiml::EpochLog;
use crate::plot::{save_panels_png, Panel, PlotError, Series};

pub fn write_csv(path: &Path, log: &[EpochLog]) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(out, "epoch,train_mse_n2,disc_ce,val_mse_n2")?;
    for e in log {
        let v = e.val_mse.map(|v| format!("{v}")).unwrap_or_default();
        writeln!(out, "{},{},{},{}", e.epoch, e.train_mse, e.disc_ce, v)?;
    }
    out.flush()
}

/// Two panels: the training MSE and the validation MSE (N²), and the discriminator's
/// cross-entropy against chance, ln(conditions).
pub fn write_png(path: &Path, log: &[EpochLog], conditions: usize) -> Result<(), PlotError> {
    let mut mse = Panel::new("φ·a residual-force MSE", "epoch", "MSE (N²)");
    mse.series.push(Series::new(
        "training batch (K-shot a)",
        log.iter().map(|e| (e.epoch as f64, e.train_mse)).collect(),
    ));
    mse.series.push(Series::new(
        "validation (a by least squares)",
        log.iter()
            .filter_map(|e| e.val_mse.map(|v| (e.epoch as f64, v)))
            .collect(),
    ));
    let mut ce = Panel::new("discriminator", "epoch", "cross-entropy");
    ce.series.push(Series::new(
        "cross-entropy",
        log.iter().map(|e| (e.epoch as f64, e.disc_ce)).collect(),
    ));
    ce.hlines.push((
        (conditions.max(1) as f64).ln(),
        "chance, ln(conditions)".into(),
    ));
    save_panels_png(path, "nfft train: DAIML loss curves", &[mse, ce], 1000, 700)
}
