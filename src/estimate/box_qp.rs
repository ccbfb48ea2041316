//! An exact solver for the small box-constrained QP behind eq. 23:
//! minimise ½xᵀHx + gᵀx subject to lo ≤ x ≤ hi, with H symmetric positive definite and
//! n ≤ 12 variables.
//!
//! Primal active-set method (Nocedal & Wright, Numerical Optimization, §16.5): each iteration
//! solves the equality-constrained subproblem on the free variables exactly by Cholesky, steps
//! to the first blocking bound, and releases the bound with the most negative multiplier once
//! the step vanishes. It terminates in finitely many iterations at the exact minimiser, warm
//! starts from the last solution (the estimator's active set rarely changes between updates)
//! and allocates nothing: every buffer is a fixed array on the stack.

use thiserror::Error;

/// The largest problem this solver takes.
pub const MAX_N: usize = crate::model::MAX_MOTORS;

#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum BoxQpError {
    #[error("box QP: expected 1..={MAX_N} variables, got {0}")]
    Size(usize),
    #[error("box QP: the Hessian restricted to the free variables is not positive definite")]
    NotPositiveDefinite,
    #[error("box QP: no convergence after {0} active-set iterations")]
    NoConvergence(usize),
    #[error("box QP: non-finite input")]
    NonFinite,
}

/// Result of a solve: the iterations it took.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxQpReport {
    pub iterations: usize,
}

/// Dense symmetric n × n matrix stored row-major in a fixed array.
pub type Hessian = [[f64; MAX_N]; MAX_N];

/// Solves in place: `x` holds the warm start on entry and the minimiser on exit.
pub fn solve(
    n: usize,
    h: &Hessian,
    g: &[f64],
    lo: &[f64],
    hi: &[f64],
    x: &mut [f64],
) -> Result<BoxQpReport, BoxQpError> {
    if n == 0 || n > MAX_N || g.len() < n || lo.len() < n || hi.len() < n || x.len() < n {
        return Err(BoxQpError::Size(n));
    }
    if !(0..n).all(|i| g[i].is_finite() && lo[i] <= hi[i] && (0..n).all(|j| h[i][j].is_finite())) {
        return Err(BoxQpError::NonFinite);
    }
    // Working set: which bound, if any, each variable is held at.
    #[derive(Clone, Copy, PartialEq)]
    enum Bound {
        Free,
        Lo,
        Hi,
    }
    let mut set = [Bound::Free; MAX_N];
    for i in 0..n {
        if !x[i].is_finite() {
            x[i] = 0.5 * (lo[i] + hi[i]);
        }
        x[i] = x[i].clamp(lo[i], hi[i]);
        if x[i] <= lo[i] {
            set[i] = Bound::Lo;
        } else if x[i] >= hi[i] {
            set[i] = Bound::Hi;
        }
    }
    let scale = (0..n)
        .map(|i| h[i][i].abs())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let step_tol = 1e-13;
    let mult_tol = 1e-12 * scale;
    let max_iter = 8 * n + 20;

    let mut grad = [0.0; MAX_N];
    let mut free = [0usize; MAX_N];
    let mut chol = [[0.0; MAX_N]; MAX_N];
    let mut rhs = [0.0; MAX_N];
    let mut p = [0.0; MAX_N];

    // True right after a full Newton step: x minimises over the current free set, so only the
    // multipliers remain to be checked (testing ‖p‖ ≈ 0 instead would fail on ill-conditioned H).
    let mut at_subspace_min = false;
    for iter in 0..max_iter {
        for i in 0..n {
            grad[i] = g[i] + (0..n).map(|j| h[i][j] * x[j]).sum::<f64>();
        }
        if at_subspace_min {
            at_subspace_min = false;
            let mut worst = None;
            let mut worst_val = -mult_tol;
            for i in 0..n {
                let lambda = match set[i] {
                    Bound::Free => continue,
                    Bound::Lo => grad[i],
                    Bound::Hi => -grad[i],
                };
                if lambda < worst_val {
                    worst_val = lambda;
                    worst = Some(i);
                }
            }
            match worst {
                None => {
                    return Ok(BoxQpReport {
                        iterations: iter + 1,
                    })
                }
                Some(i) => {
                    set[i] = Bound::Free;
                    continue;
                }
            }
        }
        let mut nf = 0;
        for i in 0..n {
            if set[i] == Bound::Free {
                free[nf] = i;
                nf += 1;
            }
        }
        // Newton step on the free variables: H_FF p_F = −grad_F.
        p[..n].fill(0.0);
        if nf > 0 {
            for a in 0..nf {
                for b in 0..nf {
                    chol[a][b] = h[free[a]][free[b]];
                }
                rhs[a] = -grad[free[a]];
            }
            cholesky_solve(nf, &mut chol, &mut rhs)?;
            for a in 0..nf {
                p[free[a]] = rhs[a];
            }
        }
        let p_norm = (0..n).map(|i| p[i].abs()).fold(0.0, f64::max);
        let x_norm = (0..n).map(|i| x[i].abs()).fold(1.0, f64::max);
        if p_norm <= step_tol * x_norm {
            at_subspace_min = true;
            continue;
        }
        // Longest feasible step along p, up to the full Newton step.
        let mut alpha = 1.0;
        let mut blocking = None;
        for a in 0..nf {
            let i = free[a];
            let limit = if p[i] < 0.0 {
                (lo[i] - x[i]) / p[i]
            } else if p[i] > 0.0 {
                (hi[i] - x[i]) / p[i]
            } else {
                continue;
            };
            if limit < alpha {
                alpha = limit.max(0.0);
                blocking = Some((i, p[i] < 0.0));
            }
        }
        for a in 0..nf {
            let i = free[a];
            x[i] = (x[i] + alpha * p[i]).clamp(lo[i], hi[i]);
        }
        if blocking.is_none() {
            at_subspace_min = true;
        }
        if let Some((i, at_lo)) = blocking {
            if at_lo {
                x[i] = lo[i];
                set[i] = Bound::Lo;
            } else {
                x[i] = hi[i];
                set[i] = Bound::Hi;
            }
        }
    }
    Err(BoxQpError::NoConvergence(max_iter))
}

/// Solves A z = rhs for symmetric positive definite A (n × n, top-left of `a`), overwriting
/// `a` with its Cholesky factor and `rhs` with z.
fn cholesky_solve(n: usize, a: &mut Hessian, rhs: &mut [f64; MAX_N]) -> Result<(), BoxQpError> {
    for j in 0..n {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k];
        }
        if d.is_nan() || d <= 0.0 || !d.is_finite() {
            return Err(BoxQpError::NotPositiveDefinite);
        }
        let d = d.sqrt();
        a[j][j] = d;
        for i in j + 1..n {
            let mut s = a[i][j];
            for k in 0..j {
                s -= a[i][k] * a[j][k];
            }
            a[i][j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = rhs[i];
        for k in 0..i {
            s -= a[i][k] * rhs[k];
        }
        rhs[i] = s / a[i][i];
    }
    for i in (0..n).rev() {
        let mut s = rhs[i];
        for k in i + 1..n {
            s -= a[k][i] * rhs[k];
        }
        rhs[i] = s / a[i][i];
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unconstrained_minimum_inside_the_box_is_the_newton_point() {
        let mut h = [[0.0; MAX_N]; MAX_N];
        h[0][0] = 2.0;
        h[1][1] = 4.0;
        h[0][1] = 1.0;
        h[1][0] = 1.0;
        let g = [-1.0, -1.0];
        let mut x = [0.0, 0.0];
        solve(2, &h, &g, &[-10.0, -10.0], &[10.0, 10.0], &mut x).unwrap();
        // H x = −g → x = (3/7, 1/7)
        assert!((x[0] - 3.0 / 7.0).abs() < 1e-12 && (x[1] - 1.0 / 7.0).abs() < 1e-12);
    }

    #[test]
    fn bounds_bind_and_release() {
        let mut h = [[0.0; MAX_N]; MAX_N];
        h[0][0] = 1.0;
        h[1][1] = 1.0;
        let g = [5.0, -0.25];
        let mut x = [0.0, -1.0]; // x1 starts at a bound it must leave
        solve(2, &h, &g, &[-1.0, -1.0], &[0.0, 0.0], &mut x).unwrap();
        assert_eq!(x[0], -1.0);
        assert_eq!(x[1], 0.0);
    }

    #[test]
    fn rejects_bad_input() {
        let h = [[0.0; MAX_N]; MAX_N];
        let mut x = [0.0];
        assert_eq!(
            solve(0, &h, &[], &[], &[], &mut []),
            Err(BoxQpError::Size(0))
        );
        assert_eq!(
            solve(1, &h, &[f64::NAN], &[0.0], &[1.0], &mut x),
            Err(BoxQpError::NonFinite)
        );
        assert_eq!(
            solve(1, &h, &[-1.0], &[0.0], &[1.0], &mut x),
            Err(BoxQpError::NotPositiveDefinite)
        );
    }
}
