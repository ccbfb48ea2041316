//! Which axes the healthy motors can still control independently.
//!
//! Rows of B are scaled by the nominal row size (Σ|B0_r,i|) so that newtons and newton-metres
//! compare, then the conditioning of the scaled B·Bᵀ decides. When all four axes are no longer
//! independent, yaw is given up first: a multirotor can fly spinning, not without roll, pitch
//! or thrust (the quad-X with one motor out is the standard case, Mueller & D'Andrea 2014).
//! Static 4 × 4 and 3 × 3 eigen-decompositions: no heap allocation.

use nalgebra::{Matrix3, Matrix4, SymmetricEigen};

use super::{ActuationMatrix, Axis, Rejection};

/// Row scales of B0: the sum of |B0_r,i| over the motors, one per axis.
pub fn row_scales(b0: &ActuationMatrix) -> [f64; 4] {
    let mut s = [0.0; 4];
    for (r, s) in s.iter_mut().enumerate() {
        *s = b0.row(r).iter().map(|v| v.abs()).sum::<f64>();
    }
    s
}

/// Refuses a nominal matrix with a row that is all zero (or not finite), naming that row's
/// axis: the motors cannot produce it at all, whatever fails.
pub fn require_nonzero_rows(scales: &[f64; 4]) -> Result<(), Rejection> {
    match Axis::ALL.into_iter().find(|a| {
        let s = scales[a.index()];
        !(s > 0.0 && s.is_finite())
    }) {
        Some(axis) => Err(Rejection::Uncontrollable {
            axis,
            detail: "the nominal actuation matrix has an all-zero row",
            yaw_given_up: false,
        }),
        None => Ok(()),
    }
}

/// Condition number sqrt(λmax/λmin) of the scaled Gram matrix on all four rows and on the
/// thrust, roll and pitch rows. Infinite when singular.
pub fn conditions(b: &ActuationMatrix, scales: &[f64; 4]) -> (f64, f64) {
    let mut g = Matrix4::<f64>::zeros();
    for r in 0..4 {
        for c in 0..4 {
            let mut acc = 0.0;
            for i in 0..b.ncols() {
                acc += b[(r, i)] / scales[r] * b[(c, i)] / scales[c];
            }
            g[(r, c)] = acc;
        }
    }
    let g3: Matrix3<f64> = g.fixed_view::<3, 3>(0, 0).into_owned();
    (
        condition(SymmetricEigen::new(g).eigenvalues.as_slice()),
        condition(SymmetricEigen::new(g3).eigenvalues.as_slice()),
    )
}

fn condition(eigenvalues: &[f64]) -> f64 {
    let max = eigenvalues
        .iter()
        .cloned()
        .fold(f64::NEG_INFINITY, f64::max);
    let min = eigenvalues.iter().cloned().fold(f64::INFINITY, f64::min);
    if !(min > 0.0) || !max.is_finite() {
        return f64::INFINITY;
    }
    (max / min).sqrt()
}

/// The axis to drop, if any, given the largest condition number accepted.
pub fn axis_to_drop(
    b: &ActuationMatrix,
    scales: &[f64; 4],
    max_condition: f64,
) -> Result<Option<Axis>, Rejection> {
    require_nonzero_rows(scales)?;
    let (all, without_yaw) = conditions(b, scales);
    if all <= max_condition {
        Ok(None)
    } else if without_yaw <= max_condition {
        Ok(Some(Axis::Yaw))
    } else {
        Err(Rejection::Uncontrollable {
            axis: Axis::Roll,
            detail: "thrust, roll and pitch are not independent even with yaw given up",
            yaw_given_up: true,
        })
    }
}
