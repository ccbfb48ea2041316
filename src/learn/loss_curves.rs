//! The loss curves of a training run, as CSV (epoch, train_mse_n2, disc_ce, val_mse_n2).

use std::io::Write;
use std::path::Path;

use super::daiml::EpochLog;

pub fn write_csv(path: &Path, log: &[EpochLog]) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(out, "epoch,train_mse_n2,disc_ce,val_mse_n2")?;
    for e in log {
        let v = e.val_mse.map(|v| format!("{v}")).unwrap_or_default();
        writeln!(out, "{},{},{},{}", e.epoch, e.train_mse, e.disc_ce, v)?;
    }
    out.flush()
}
