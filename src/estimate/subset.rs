//! The best explanations of one and of two failed motors, by exhaustive search.
//!
//! The ℓ1 program is a convex stand-in for "the fewest motors that explain the data". Where it
//! picks the wrong support, no alternative derived from its own solution recovers the right one
//! (closed loop, 2 + 3 at 50 % without rpm: ℓ1 names motor 8 alone, and with 8 held healthy it
//! names 3 + 4). With m ≤ 12 motors there are at most 12 singles and 66 pairs, each a 1- or
//! 2-variable least squares on the box: cheap enough to search them all while a failure is
//! suspected, on the sums since the onset.

use super::box_qp::Hessian;
use crate::model::MAX_MOTORS;

/// For each motor, its twins (bit j = motor j+1): the rotors opposite it on the frame with the
/// same spin, equal thrust, so that the two losing thrust alike change only thrust and yaw.
/// A pair of twins is never the one explanation of its data: their unequal losses δ_i > δ_j
/// are motor i at δ_i − δ_j plus both at δ_j, and both at δ_j is any other twin pair at δ_j
/// (docs/estimator.md, "Identifiability without rpm"), so the pair fits exactly as well as a
/// single and another twin pair.
pub fn twins(b0: &[[f64; 4]]) -> [u16; MAX_MOTORS] {
    let m = b0.len().min(MAX_MOTORS);
    let scale = b0[..m]
        .iter()
        .flat_map(|c| c.iter().map(|v| v.abs()))
        .fold(0.0, f64::max);
    let tol = 1e-6 * scale;
    let mut out = [0u16; MAX_MOTORS];
    for i in 0..m {
        for j in 0..m {
            let (a, b) = (&b0[i], &b0[j]);
            if i != j
                && (a[0] - b[0]).abs() <= tol
                && (a[1] + b[1]).abs() <= tol
                && (a[2] + b[2]).abs() <= tol
                && a[3] * b[3] > 0.0
                && (a[3] - b[3]).abs() <= tol
            {
                out[i] |= 1 << j;
            }
        }
    }
    out
}

/// One explanation: the motors in it (bit i = motor i+1), their η̄, and its misfit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Support {
    pub motors: u16,
    pub eta_bar: [f64; MAX_MOTORS],
    pub misfit: f64,
}

/// The best and the runner-up explanation of each size.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Ranking {
    pub single: [Option<Support>; 2],
    pub pair: [Option<Support>; 2],
}

/// The least squares R(x) = c − 2bᵀx + xᵀMx on η̄ ∈ [−1, hi], over every support of one and of
/// two motors (the others held at 0, healthy).
pub fn rank(
    m: usize,
    mm: &Hessian,
    b: &[f64; MAX_MOTORS],
    c: f64,
    hi: &[f64; MAX_MOTORS],
) -> Ranking {
    let m = m.min(MAX_MOTORS);
    let misfit = |x: &[f64; MAX_MOTORS], s: &[usize]| -> f64 {
        let mut r = c;
        for &i in s {
            r -= 2.0 * b[i] * x[i];
            for &j in s {
                r += x[i] * mm[i][j] * x[j];
            }
        }
        r
    };
    let one = |i: usize| -> f64 {
        if mm[i][i] > 0.0 {
            (b[i] / mm[i][i]).clamp(-1.0, hi[i])
        } else {
            0.0
        }
    };
    let mut out = Ranking::default();
    let keep = |slot: &mut [Option<Support>; 2], s: Support| {
        if slot[0].is_none_or(|b| s.misfit < b.misfit) {
            slot[1] = slot[0];
            slot[0] = Some(s);
        } else if slot[1].is_none_or(|b| s.misfit < b.misfit) {
            slot[1] = Some(s);
        }
    };
    for i in 0..m {
        let mut x = [0.0; MAX_MOTORS];
        x[i] = one(i);
        let r = misfit(&x, &[i]);
        keep(
            &mut out.single,
            Support {
                motors: 1 << i,
                eta_bar: x,
                misfit: r,
            },
        );
    }
    for i in 0..m {
        for j in i + 1..m {
            let x = pair(mm, b, hi, i, j);
            let r = misfit(&x, &[i, j]);
            keep(
                &mut out.pair,
                Support {
                    motors: (1 << i) | (1 << j),
                    eta_bar: x,
                    misfit: r,
                },
            );
        }
    }
    out
}

/// The fit of one given support of one or two motors (bit i = motor i+1); None for others.
pub fn fit(
    m: usize,
    mm: &Hessian,
    b: &[f64; MAX_MOTORS],
    c: f64,
    hi: &[f64; MAX_MOTORS],
    motors: u16,
) -> Option<Support> {
    // At most two motors: a fixed buffer, since the estimator's update allocates nothing.
    let mut buf = [0usize; 3];
    let mut n = 0;
    for i in (0..m.min(MAX_MOTORS)).filter(|&i| motors & (1 << i) != 0) {
        if n == buf.len() {
            return None;
        }
        buf[n] = i;
        n += 1;
    }
    let idx = &buf[..n];
    let x = match idx {
        [i] => {
            let mut x = [0.0; MAX_MOTORS];
            if mm[*i][*i] > 0.0 {
                x[*i] = (b[*i] / mm[*i][*i]).clamp(-1.0, hi[*i]);
            }
            x
        }
        [i, j] => pair(mm, b, hi, *i, *j),
        _ => return None,
    };
    let mut r = c;
    for &i in idx {
        r -= 2.0 * b[i] * x[i];
        for &j in idx {
            r += x[i] * mm[i][j] * x[j];
        }
    }
    Some(Support {
        motors,
        eta_bar: x,
        misfit: r,
    })
}

/// The 2-variable box least squares: the unconstrained solution if inside the box, else the
/// best of the four edges (each a 1-variable clamp with the other at its bound).
fn pair(
    mm: &Hessian,
    b: &[f64; MAX_MOTORS],
    hi: &[f64; MAX_MOTORS],
    i: usize,
    j: usize,
) -> [f64; MAX_MOTORS] {
    let (a, c, d) = (mm[i][i], mm[i][j], mm[j][j]);
    let det = a * d - c * c;
    let mut best = [0.0; MAX_MOTORS];
    let mut best_r = f64::INFINITY;
    let eval = |xi: f64, xj: f64| -> f64 {
        -2.0 * (b[i] * xi + b[j] * xj) + a * xi * xi + 2.0 * c * xi * xj + d * xj * xj
    };
    let mut consider = |xi: f64, xj: f64, best: &mut [f64; MAX_MOTORS]| {
        if !(xi.is_finite() && xj.is_finite()) {
            return;
        }
        let r = eval(xi, xj);
        if r < best_r {
            best_r = r;
            best[i] = xi;
            best[j] = xj;
        }
    };
    if det > 1e-12 * (a * d).abs().max(1e-300) {
        let xi = (d * b[i] - c * b[j]) / det;
        let xj = (a * b[j] - c * b[i]) / det;
        if (-1.0..=hi[i]).contains(&xi) && (-1.0..=hi[j]).contains(&xj) {
            consider(xi, xj, &mut best);
            return best;
        }
    }
    for xj in [-1.0, hi[j]] {
        let xi = if a > 0.0 {
            ((b[i] - c * xj) / a).clamp(-1.0, hi[i])
        } else {
            0.0
        };
        consider(xi, xj, &mut best);
    }
    for xi in [-1.0, hi[i]] {
        let xj = if d > 0.0 {
            ((b[j] - c * xi) / d).clamp(-1.0, hi[j])
        } else {
            0.0
        };
        consider(xi, xj, &mut best);
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn columns(file: &str) -> Vec<[f64; 4]> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
        let text = std::fs::read_to_string(&path).unwrap();
        let v = crate::model::Vehicle::from_toml_str(&text, &path).unwrap();
        let b0 = v.b0();
        (0..b0.ncols())
            .map(|i| [b0[(0, i)], b0[(1, i)], b0[(2, i)], b0[(3, i)]])
            .collect()
    }

    /// The plus-octocopter's twins are the same-spin opposite pairs of docs/estimator.md's
    /// identifiability table, 1+2, 7+8, 3+6 and 4+5, and nothing else; the hexa-X has none
    /// (its opposite rotors spin the other way).
    #[test]
    fn twins_are_the_same_spin_opposite_rotors() {
        let t = twins(&columns("params/octocopter.toml"));
        let pairs: Vec<(usize, usize)> = (0..8)
            .flat_map(|i| (i + 1..8).map(move |j| (i, j)))
            .filter(|&(i, j)| t[i] & (1 << j) != 0)
            .map(|(i, j)| (i + 1, j + 1))
            .collect();
        assert_eq!(pairs, vec![(1, 2), (3, 6), (4, 5), (7, 8)]);
        for i in 0..8 {
            assert_eq!(t[i].count_ones(), 1, "motor {}", i + 1);
        }
        let hexa = twins(&columns("params/hexa-x.toml"));
        assert!(hexa.iter().all(|&b| b == 0), "{hexa:?}");
    }

    /// Sums of a noiseless residual y = A x_true for a random-ish A: the search finds x_true's
    /// support and level, and ranks it first with a misfit of ~0.
    #[test]
    fn finds_the_pair_that_made_the_data() {
        let m = 6;
        let a: Vec<[f64; 4]> = (0..m)
            .map(|i| {
                let ang = i as f64 * 1.047 + 0.3;
                [
                    1.0,
                    ang.cos(),
                    ang.sin(),
                    if i % 2 == 0 { 0.2 } else { -0.2 },
                ]
            })
            .collect();
        let mut x_true = [0.0; MAX_MOTORS];
        x_true[1] = -0.5;
        x_true[4] = -0.3;
        let mut y = [0.0; 4];
        for r in 0..4 {
            y[r] = (0..m).map(|i| a[i][r] * x_true[i]).sum();
        }
        let mut mm = [[0.0; MAX_MOTORS]; MAX_MOTORS];
        let mut b = [0.0; MAX_MOTORS];
        for i in 0..m {
            b[i] = (0..4).map(|r| a[i][r] * y[r]).sum();
            for j in 0..m {
                mm[i][j] = (0..4).map(|r| a[i][r] * a[j][r]).sum();
            }
        }
        let c: f64 = y.iter().map(|v| v * v).sum();
        let rank = rank(m, &mm, &b, c, &[0.0; MAX_MOTORS]);
        let best = rank.pair[0].unwrap();
        assert_eq!(best.motors, 0b10010);
        assert!((best.eta_bar[1] + 0.5).abs() < 1e-9 && (best.eta_bar[4] + 0.3).abs() < 1e-9);
        assert!(best.misfit.abs() < 1e-9);
        assert!(rank.pair[1].unwrap().misfit > 1e-3);
        assert!(rank.single[0].unwrap().misfit > 1e-3);
    }

    #[test]
    fn respects_the_box() {
        let mut mm = [[0.0; MAX_MOTORS]; MAX_MOTORS];
        mm[0][0] = 1.0;
        mm[1][1] = 1.0;
        let mut b = [0.0; MAX_MOTORS];
        b[0] = -3.0; // wants η̄ = −3, below the box
        b[1] = 0.5; // wants η̄ = +0.5, above it
        let r = rank(2, &mm, &b, 10.0, &[0.0; MAX_MOTORS]);
        let p = r.pair[0].unwrap();
        assert_eq!(p.eta_bar[0], -1.0);
        assert_eq!(p.eta_bar[1], 0.0);
    }
}
