//! Which failures the data can tell apart without rpm, and by how much.
//!
//! In steady flight every sample has the same regressor, so what separates a failure from
//! another explanation of it is only the difference of the two wrenches: the evidence against
//! the wrong one grows as that difference squared over the rows' noise, times the time it is
//! watched. For a loss η on a frame flying commands u this finds the explanation by one or two
//! other motors that comes nearest to the failure's wrench (noise-weighted least squares on the
//! box, the fault model of eq. 23 with the rotors' drag of estimate/rotor_drag.rs), and how far
//! it misses on each row. docs/estimator.md ("Identifiability without rpm") tabulates it for the
//! shipped octocopter against the estimator's pair table.

use super::box_qp::Hessian;
use super::subset;
use crate::model::MAX_MOTORS;

/// How many times the alternative's drag share is re-solved from its own η: the share depends
/// on the loss it is solved for, as in the estimator (split_sums.rs), so it is a fixed point.
const DRAG_SHARE_PASSES: usize = 4;

/// The frame and flight condition the question is asked in.
pub struct Condition<'a> {
    /// Fault-model column of each rotor per unit command [thrust N, roll, pitch, yaw N·m]: B0's.
    pub thrust: &'a [[f64; 4]],
    /// Each healthy rotor's drag wrench per unit command (estimate/rotor_drag.rs `columns`);
    /// zeros in hover.
    pub drag: &'a [[f64; 4]],
    /// The commands the frame flies, 0..1.
    pub u: &'a [f64],
    /// The rows' noise, same units as the columns: each row's weight is 1/σ².
    pub sigma: [f64; 4],
}

/// The explanation nearest to a failure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest {
    /// Its motors, bit i = motor i+1.
    pub motors: u16,
    /// η of every motor under it (1 outside `motors`).
    pub eta: [f64; MAX_MOTORS],
    /// Its wrench minus the failure's [thrust N, roll, pitch, yaw N·m].
    pub difference: [f64; 4],
    /// √Σ(difference_r/σ_r)²: how many σ one sample separates the two by.
    pub separation_sigma: f64,
}

/// Why no answer could be given.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IdentifiabilityError {
    /// Columns, commands and η disagree on the motor count, or it is outside 2..=MAX_MOTORS.
    Shape,
    /// A σ is not finite and positive.
    Noise,
    /// A column, command or η is not finite, or η is outside [0, 1].
    Value,
    /// No motor has η < 1.
    NoFailure,
}

/// The wrench a loss `eta` takes away (negative where thrust is lost): the thrust part ∝ 1 − η,
/// the drag part ∝ 1 − √η (drag goes as √T).
pub fn fault_wrench(c: &Condition, eta: &[f64]) -> [f64; 4] {
    let mut y = [0.0; 4];
    for (i, &e) in eta.iter().enumerate().take(c.u.len()) {
        for (r, yr) in y.iter_mut().enumerate() {
            *yr -= c.u[i] * ((1.0 - e) * c.thrust[i][r] + (1.0 - e.sqrt()) * c.drag[i][r]);
        }
    }
    y
}

/// The explanation by one or two motors, other than the failed set and not containing it,
/// whose wrench comes nearest to the failure `eta`'s.
pub fn nearest_alternative(c: &Condition, eta: &[f64]) -> Result<Nearest, IdentifiabilityError> {
    nearest_among(c, eta, 2)
}

/// The same among single motors only: what the ℓ1 prior, which prefers fewer motors, reaches
/// for first.
pub fn nearest_single(c: &Condition, eta: &[f64]) -> Result<Nearest, IdentifiabilityError> {
    nearest_among(c, eta, 1)
}

fn nearest_among(
    c: &Condition,
    eta: &[f64],
    max_motors: u32,
) -> Result<Nearest, IdentifiabilityError> {
    let m = c.u.len();
    if !(2..=MAX_MOTORS).contains(&m) || c.thrust.len() != m || c.drag.len() != m || eta.len() != m
    {
        return Err(IdentifiabilityError::Shape);
    }
    if !c.sigma.iter().all(|s| s.is_finite() && *s > 0.0) {
        return Err(IdentifiabilityError::Noise);
    }
    let finite = |col: &[f64; 4]| col.iter().all(|v| v.is_finite());
    if !(c.thrust.iter().all(finite)
        && c.drag.iter().all(finite)
        && c.u.iter().all(|u| u.is_finite())
        && eta.iter().all(|e| (0.0..=1.0).contains(e)))
    {
        return Err(IdentifiabilityError::Value);
    }
    let failed = (0..m)
        .filter(|&i| eta[i] < 1.0)
        .fold(0u16, |s, i| s | (1 << i));
    if failed == 0 {
        return Err(IdentifiabilityError::NoFailure);
    }
    let y = fault_wrench(c, eta);
    let w = c.sigma.map(|s| 1.0 / (s * s));
    let mut best: Option<Nearest> = None;
    for i in 0..m {
        for j in i..m {
            let set = (1u16 << i) | (1 << j);
            if set == failed || set & failed == failed || set.count_ones() > max_motors {
                continue;
            }
            let Some(n) = fit_set(c, &y, &w, set) else {
                continue;
            };
            if best.is_none_or(|b| n.separation_sigma < b.separation_sigma) {
                best = Some(n);
            }
        }
    }
    best.ok_or(IdentifiabilityError::Shape)
}

/// The box least squares of `set` against y, its drag share re-solved from its own η.
fn fit_set(c: &Condition, y: &[f64; 4], w: &[f64; 4], set: u16) -> Option<Nearest> {
    let m = c.u.len();
    let mut share = [0.5; MAX_MOTORS];
    let mut eta = [1.0; MAX_MOTORS];
    for _ in 0..DRAG_SHARE_PASSES {
        let mut col = [[0.0; 4]; MAX_MOTORS];
        for i in 0..m {
            for r in 0..4 {
                col[i][r] = c.u[i] * (c.thrust[i][r] + share[i] * c.drag[i][r]);
            }
        }
        let mut mm: Hessian = [[0.0; MAX_MOTORS]; MAX_MOTORS];
        let mut b = [0.0; MAX_MOTORS];
        for i in 0..m {
            b[i] = (0..4).map(|r| w[r] * col[i][r] * y[r]).sum();
            for j in 0..m {
                mm[i][j] = (0..4).map(|r| w[r] * col[i][r] * col[j][r]).sum();
            }
        }
        let cc: f64 = (0..4).map(|r| w[r] * y[r] * y[r]).sum();
        let s = subset::fit(m, &mm, &b, cc, &[0.0; MAX_MOTORS], set)?;
        for i in 0..m {
            eta[i] = (1.0 + s.eta_bar[i]).clamp(0.0, 1.0);
            share[i] = 1.0 / (1.0 + eta[i].sqrt());
        }
    }
    let alt = fault_wrench(c, &eta[..m]);
    let difference = [0, 1, 2, 3].map(|r| alt[r] - y[r]);
    let separation_sigma = (0..4)
        .map(|r| w[r] * difference[r] * difference[r])
        .sum::<f64>()
        .sqrt();
    Some(Nearest {
        motors: set,
        eta,
        difference,
        separation_sigma,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plus-octocopter with every rotor at one radius, spins alternating by pairs as the
    /// shipped one's (CW at 0°, 180°, 270°, 90°; CCW at 45°, 135°, 315°, 225°).
    fn regular_octo() -> Vec<[f64; 4]> {
        let deg = [0.0, 180.0, 45.0, 135.0, 315.0, 225.0, 270.0, 90.0f64];
        let yaw = [-1.0, -1.0, 1.0, 1.0, 1.0, 1.0, -1.0, -1.0];
        (0..8)
            .map(|i| {
                let a = deg[i].to_radians();
                [10.0, -a.sin(), a.cos(), 0.05 * yaw[i]]
            })
            .collect()
    }

    fn hover<'a>(thrust: &'a [[f64; 4]], drag: &'a [[f64; 4]], u: &'a [f64]) -> Condition<'a> {
        Condition {
            thrust,
            drag,
            u,
            sigma: [0.5, 0.05, 0.05, 0.01],
        }
    }

    #[test]
    fn a_twin_pair_is_matched_exactly_by_the_other_twin_pair() {
        let a = regular_octo();
        let d = vec![[0.0; 4]; 8];
        let u = vec![0.4; 8];
        // 1 + 2 (0° and 180°, both CW) at 50 %: 7 + 8 (270° and 90°, CW) at 50 % is the same
        // wrench.
        let mut eta = [1.0; 8];
        eta[0] = 0.5;
        eta[1] = 0.5;
        let n = nearest_alternative(&hover(&a, &d, &u), &eta).unwrap();
        assert_eq!(n.motors, (1 << 6) | (1 << 7), "{n:?}");
        assert!(n.separation_sigma < 1e-6, "{n:?}");
        assert!((n.eta[6] - 0.5).abs() < 1e-9 && (n.eta[7] - 0.5).abs() < 1e-9);
    }

    #[test]
    fn a_135_degree_pair_is_mimicked_by_the_45_degree_pair_at_the_layouts_ratio() {
        let a = regular_octo();
        let d = vec![[0.0; 4]; 8];
        let u = vec![0.4; 8];
        // 1 (0°, CW) + 4 (135°, CCW) at δ = 0.3 each; bisector 67.5°, the 45° pair on it is
        // 3 (45°, CCW) + 8 (90°, CW), which makes the same moment at δ·cos 67.5°/cos 22.5°, the
        // same yaw (one CW, one CCW), and 2·0.3·(1 − 0.414) of one rotor's thrust less lost.
        let mut eta = [1.0; 8];
        eta[0] = 0.7;
        eta[3] = 0.7;
        let c = Condition {
            // The moments weigh far more than thrust, so the fit matches them and shows
            // the thrust it cannot.
            sigma: [5.0, 0.001, 0.001, 0.001],
            ..hover(&a, &d, &u)
        };
        let n = nearest_alternative(&c, &eta).unwrap();
        assert_eq!(n.motors, (1 << 2) | (1 << 7), "{n:?}");
        let ratio = 67.5f64.to_radians().cos() / 22.5f64.to_radians().cos();
        assert!((1.0 - n.eta[2] - 0.3 * ratio).abs() < 1e-3, "{n:?}");
        let thrust_less = 2.0 * 0.3 * (1.0 - ratio) * 10.0 * 0.4;
        assert!((n.difference[0] - thrust_less).abs() < 0.02, "{n:?}");
        assert!(n.difference[1].abs() < 1e-3 && n.difference[3].abs() < 1e-3);
    }

    #[test]
    fn bad_input_is_refused_not_answered() {
        let a = regular_octo();
        let d = vec![[0.0; 4]; 8];
        let u = vec![0.4; 8];
        let c = hover(&a, &d, &u);
        assert_eq!(
            nearest_alternative(&c, &[1.0; 8]),
            Err(IdentifiabilityError::NoFailure)
        );
        assert_eq!(
            nearest_alternative(&c, &[0.5; 7]),
            Err(IdentifiabilityError::Shape)
        );
        let mut eta = [1.0; 8];
        eta[0] = f64::NAN;
        assert_eq!(
            nearest_alternative(&c, &eta),
            Err(IdentifiabilityError::Value)
        );
        let bad = Condition {
            sigma: [0.5, 0.0, 0.05, 0.01],
            ..hover(&a, &d, &u)
        };
        eta[0] = 0.5;
        assert_eq!(
            nearest_alternative(&bad, &eta),
            Err(IdentifiabilityError::Noise)
        );
    }
}
