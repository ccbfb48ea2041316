//! The operating envelope of an allocation: which wrenches it maps into 0 ≤ u ≤ 1.
//!
//! Eq. 32 asks for u ∈ [0,1] at the thrust-only vertex A_T and at the hover-plus-torque
//! vertices h·A_T ± A_i. After the eq. 33 rescaling those vertices are wrenches, which is what
//! [`Envelope`] records; [`attainable`] measures, for any allocation, how much torque fits at a
//! given thrust (the table in docs/allocation.md).

use super::{AllocationMatrix, Axis};

/// Wrenches that an allocation promises to map into [0,1]^m.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Envelope {
    /// Collective thrust, zero torque (N): the vertex u = A·[T_max, 0, 0, 0].
    pub thrust_max_n: f64,
    /// Thrust at which the torque vertices sit (N): h·T_max for the program of eq. 32.
    pub hover_thrust_n: f64,
    /// Roll, pitch, yaw moment magnitude (N·m) reachable in both signs at `hover_thrust_n`.
    /// Zero for a dropped axis.
    pub torque_nm: [f64; 3],
    /// Yaw given up as a two-sided axis but kept at the lowest priority (`MinimumNormYaw`):
    /// the positive and the negative yaw moment (N·m) its column reaches at `hover_thrust_n`,
    /// one of them near zero. None when yaw is two-sided or its column is zero.
    pub yaw_one_sided_nm: Option<[f64; 2]>,
}

/// How much moment an allocation can command about each axis at one thrust.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Attainable {
    /// Whether u = A·[T, 0, 0, 0] itself lies in [0,1]^m. When it does not, no moment is
    /// attainable at this thrust and every figure below is zero.
    pub thrust_feasible: bool,
    /// Largest positive moment (N·m) per torque axis with every u_i in [0,1].
    pub positive_nm: [f64; 3],
    /// Largest negative moment magnitude (N·m) per torque axis.
    pub negative_nm: [f64; 3],
}

impl Attainable {
    /// The smaller of the two signs: what the vehicle can count on about `axis`.
    pub fn symmetric_nm(&self, axis: Axis) -> f64 {
        match axis {
            Axis::Thrust => 0.0,
            a => {
                let j = a.index() - 1;
                self.positive_nm[j].min(self.negative_nm[j])
            }
        }
    }
}

/// Moment range about each torque axis at collective thrust `thrust_n`, for allocation `a`.
///
/// u(τ) = A_T·T + A_j·τ is linear in τ, so the range is the tightest ratio over the motors.
/// `tolerance` widens [0,1] a little so that solver round-off does not read as infeasible.
pub fn attainable(a: &AllocationMatrix, thrust_n: f64, tolerance: f64) -> Attainable {
    let m = a.nrows();
    let lo = -tolerance;
    let hi = 1.0 + tolerance;
    let mut out = Attainable {
        thrust_feasible: true,
        ..Attainable::default()
    };
    for i in 0..m {
        let u0 = a[(i, 0)] * thrust_n;
        if !(lo..=hi).contains(&u0) {
            out.thrust_feasible = false;
        }
    }
    if !out.thrust_feasible {
        return out;
    }
    for j in 0..3 {
        let mut pos = f64::INFINITY;
        let mut neg = f64::INFINITY;
        for i in 0..m {
            let u0 = a[(i, 0)] * thrust_n;
            let d = a[(i, j + 1)];
            if d > 0.0 {
                pos = pos.min((hi - u0) / d);
                neg = neg.min((u0 - lo) / d);
            } else if d < 0.0 {
                pos = pos.min((u0 - lo) / -d);
                neg = neg.min((hi - u0) / -d);
            }
        }
        // A zero column commands nothing: report zero rather than an infinite range.
        let zero_column = (0..m).all(|i| a[(i, j + 1)] == 0.0);
        out.positive_nm[j] = if zero_column { 0.0 } else { pos.max(0.0) };
        out.negative_nm[j] = if zero_column { 0.0 } else { neg.max(0.0) };
    }
    out
}
