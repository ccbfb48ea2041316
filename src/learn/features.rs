//! φ's inputs: the layout (which groups, in which order), built with the estimator's own
//! `raw_inputs` so that training and flight feed the MLP the same numbers, and the
//! per-input normalisation stored in the weights file (x ← (x − mean)/std).

use super::dataset::Row;
use crate::estimate::basis::{raw_inputs, InputGroup};

/// Neural-Fly's published layout: velocity, attitude quaternion, PWM / 1000 (11 inputs for
/// a quadrotor, 15 for an octocopter).
pub const DEFAULT_LAYOUT: &str = "v_ned,q_wxyz,pwm_div_1000";

/// An input whose spread is below this is constant in the data: dividing by its std would
/// blow up whatever noise it has in flight.
const MIN_STD: f64 = 1e-3;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LayoutError {
    #[error("input layout: unknown group `{0}` (expected v_ned, v_body, q_wxyz, pwm_div_1000, u)")]
    Unknown(String),
    #[error("input layout is empty")]
    Empty,
}

#[derive(Clone, Debug, PartialEq)]
pub struct InputLayout {
    /// The text stored in the weights file (`input_layout`).
    pub text: String,
    pub groups: Vec<InputGroup>,
    pub motors: usize,
}

impl InputLayout {
    pub fn parse(text: &str, motors: usize) -> Result<Self, LayoutError> {
        let mut groups = Vec::new();
        for t in text.split(',').filter(|t| !t.trim().is_empty()) {
            groups.push(InputGroup::parse(t).ok_or_else(|| LayoutError::Unknown(t.trim().into()))?);
        }
        if groups.is_empty() {
            return Err(LayoutError::Empty);
        }
        let text = text
            .split(',')
            .map(str::trim)
            .filter(|t| !t.is_empty())
            .collect::<Vec<_>>()
            .join(",");
        Ok(InputLayout {
            text,
            groups,
            motors,
        })
    }

    pub fn width(&self) -> usize {
        self.groups.iter().map(|g| g.width(self.motors)).sum()
    }

    /// Raw inputs of `rows`, row-major (rows × width).
    pub fn matrix(&self, rows: &[Row]) -> Vec<f64> {
        let w = self.width();
        let mut out = vec![0.0; rows.len() * w];
        for (r, chunk) in rows.iter().zip(out.chunks_exact_mut(w)) {
            raw_inputs(&self.groups, self.motors, &r.input, chunk);
        }
        out
    }
}

/// Per-input mean and standard deviation.
#[derive(Clone, Debug, PartialEq)]
pub struct Normalisation {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

impl Normalisation {
    /// From a row-major matrix of `width` columns.
    pub fn fit(x: &[f64], width: usize) -> Self {
        let n = (x.len() / width.max(1)).max(1) as f64;
        let mut mean = vec![0.0; width];
        for row in x.chunks_exact(width) {
            for (m, v) in mean.iter_mut().zip(row) {
                *m += v / n;
            }
        }
        let mut var = vec![0.0; width];
        for row in x.chunks_exact(width) {
            for ((s, v), m) in var.iter_mut().zip(row).zip(&mean) {
                *s += (v - m) * (v - m) / n;
            }
        }
        Normalisation {
            mean,
            std: var.iter().map(|v| v.sqrt().max(MIN_STD)).collect(),
        }
    }

    pub fn apply(&self, x: &mut [f64]) {
        let w = self.mean.len();
        for row in x.chunks_exact_mut(w) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = (*v - m) / s;
            }
        }
    }
}
