//! Scores a basis the way Neural-Fly reports it: per condition, a fitted by least squares on
//! the whole condition, then the residual-force MSE of φ(x)ᵀa, against the same condition's
//! mean predictor and zero predictor. MSE is the mean over rows and the three axes of the
//! squared error, N².

use nalgebra::{DMatrix, Vector3};

use super::dataset::{Condition, Row};
use crate::estimate::basis::{Basis, ForceFrame};

/// Least-squares a (h × 3) of `y ≈ φ a` and the MSE it leaves; φ is rows × h. A relative ridge
/// of 1e-9 keeps a rank-deficient φ (a dead ReLU feature) solvable without changing a full one.
pub fn least_squares(phi: &DMatrix<f64>, y: &DMatrix<f64>) -> (DMatrix<f64>, f64) {
    let h = phi.ncols();
    let mut g = phi.transpose() * phi;
    let scale = (g.trace() / h.max(1) as f64).max(1e-12);
    for i in 0..h {
        g[(i, i)] += 1e-9 * scale;
    }
    let rhs = phi.transpose() * y;
    let a = match g.clone().cholesky() {
        Some(c) => c.solve(&rhs),
        None => g
            .pseudo_inverse(1e-12)
            .map(|p| p * &rhs)
            .unwrap_or_else(|_| DMatrix::zeros(h, y.ncols())),
    };
    let err = phi * &a - y;
    let mse = err.norm_squared() / (y.len().max(1) as f64);
    (a, mse)
}

/// Labels in `frame`, rows × 3.
pub fn labels(rows: &[Row], frame: ForceFrame) -> DMatrix<f64> {
    DMatrix::from_fn(rows.len(), 3, |r, c| match frame {
        ForceFrame::Body => rows[r].force_body_n[c],
        ForceFrame::Ned => rows[r].force_ned_n()[c],
    })
}

/// φ(x) of every row, rows × h.
pub fn basis_matrix(basis: &mut dyn Basis, rows: &[Row]) -> DMatrix<f64> {
    let h = basis.h();
    let mut out = DMatrix::zeros(rows.len(), h);
    let mut buf = vec![0.0; h];
    for (r, row) in rows.iter().enumerate() {
        basis.eval(&row.input, &mut buf);
        for (c, v) in buf.iter().enumerate() {
            out[(r, c)] = *v;
        }
    }
    out
}

/// MSE of φᵀa with a fitted on all of `rows`.
pub fn fitted_mse(basis: &mut dyn Basis, rows: &[Row]) -> f64 {
    let phi = basis_matrix(basis, rows);
    least_squares(&phi, &labels(rows, basis.frame())).1
}

/// MSE of the condition's own mean force (the error is frame-independent per row; the mean
/// is taken in NED, where a steady wind's force is constant).
pub fn mean_mse(rows: &[Row]) -> f64 {
    let n = rows.len().max(1) as f64;
    let mean: Vector3<f64> = rows.iter().map(Row::force_ned_n).sum::<Vector3<f64>>() / n;
    rows.iter()
        .map(|r| (r.force_ned_n() - mean).norm_squared())
        .sum::<f64>()
        / (3.0 * n)
}

pub fn zero_mse(rows: &[Row]) -> f64 {
    let n = rows.len().max(1) as f64;
    rows.iter()
        .map(|r| r.force_body_n.norm_squared())
        .sum::<f64>()
        / (3.0 * n)
}

/// One line of the evaluation table.
#[derive(Clone, Debug, PartialEq)]
pub struct ConditionScore {
    pub name: String,
    pub rows: usize,
    pub zero_mse: f64,
    pub mean_mse: f64,
    /// The analytic drag basis (the estimator's default), a fitted the same way.
    pub drag_mse: f64,
    /// The trained φ, loaded through the estimator's loader.
    pub phi_mse: f64,
}

pub fn score(
    conditions: &[Condition],
    drag: &mut dyn Basis,
    phi: &mut dyn Basis,
) -> Vec<ConditionScore> {
    conditions
        .iter()
        .map(|c| ConditionScore {
            name: c.name.clone(),
            rows: c.rows.len(),
            zero_mse: zero_mse(&c.rows),
            mean_mse: mean_mse(&c.rows),
            drag_mse: fitted_mse(drag, &c.rows),
            phi_mse: fitted_mse(phi, &c.rows),
        })
        .collect()
}

/// The table `nfft train` prints, with Neural-Fly's published analogue beside it.
pub fn table(scores: &[ConditionScore]) -> String {
    let mut s = String::from(
        "condition                     rows   zero N²   mean N²   drag·a N²   φ·a N²   φ/mean\n",
    );
    for c in scores {
        s.push_str(&format!(
            "{:<28} {:>6} {:>9.3} {:>9.3} {:>11.3} {:>8.3} {:>8.2}\n",
            c.name,
            c.rows,
            c.zero_mse,
            c.mean_mse,
            c.drag_mse,
            c.phi_mse,
            c.phi_mse / c.mean_mse.max(1e-12)
        ));
    }
    s.push_str("Neural-Fly (published, own data): wind 0/4.2/8.5/12.1 m/s: mean 1.17/1.23/2.07/4.08 N², φ·a 0.45/0.74/1.17/1.89 N² (φ/mean 0.38/0.60/0.57/0.46)\n");
    s
}
