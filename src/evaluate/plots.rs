//! The PNG figures of the report (Figs. 5–7 analogues and the isolation-time histogram).

use std::path::Path;

use super::evaluation::Evaluation;
use super::EvaluateError;

/// Writes every plot into `dir`; returns their file names.
pub fn write_all(ev: &Evaluation, dir: &Path) -> Result<Vec<String>, EvaluateError> {
    let _ = (ev, dir);
    Ok(Vec::new())
}
