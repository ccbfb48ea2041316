//! Baseline allocations behind the same [`Method`] interface, for comparison (paper §III-C):
//! the Moore–Penrose right pseudo-inverse, sign(Bᵀ) (eq. 31), and PX4's handling of a failed
//! motor (src/modules/control_allocator: zero the failed motor's effectiveness column and
//! re-invert with the pseudo-inverse). None of them knows about motor limits, so each reports
//! as its envelope what it can actually reach at the given hover thrust.

use nalgebra::Matrix4;

use super::controllability::{axis_to_drop, row_scales};
use super::envelope::{attainable, Envelope};
use super::{
    validate_input, validate_output, ActuationMatrix, AllocationMatrix, Axis, Method, Rejection,
    Solved,
};

/// What every baseline needs to know about the vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaselineSettings {
    /// Collective thrust (N) at which the torque envelope is measured: the hover thrust.
    pub hover_thrust_n: f64,
    /// Largest condition number of the row-scaled B·Bᵀ before yaw is given up.
    pub max_condition: f64,
}

/// Fills the envelope of an unconstrained allocation from what it reaches at hover thrust.
fn measured_envelope(a: &AllocationMatrix, dropped: Option<Axis>, hover_thrust_n: f64) -> Envelope {
    let mut thrust_max_n = f64::INFINITY;
    for i in 0..a.nrows() {
        let at = a[(i, 0)];
        if at > 0.0 {
            thrust_max_n = thrust_max_n.min(1.0 / at);
        } else if at < 0.0 {
            // A negative thrust entry: no positive collective thrust keeps u ≥ 0.
            thrust_max_n = 0.0;
        }
    }
    if !thrust_max_n.is_finite() {
        thrust_max_n = 0.0;
    }
    let reach = attainable(a, hover_thrust_n, 0.0);
    let mut torque_nm = [0.0; 3];
    for axis in Axis::TORQUES {
        if dropped != Some(axis) {
            torque_nm[axis.index() - 1] = reach.symmetric_nm(axis);
        }
    }
    Envelope {
        thrust_max_n,
        hover_thrust_n,
        torque_nm,
        yaw_one_sided_nm: None,
    }
}

/// A = Bᵀ(B·Bᵀ)⁻¹ on the kept rows; a dropped axis gets a zero column. No heap allocation.
pub(super) fn right_pseudo_inverse(
    b: &ActuationMatrix,
    dropped: Option<Axis>,
    out: &mut AllocationMatrix,
) -> Result<(), Rejection> {
    let m = b.ncols();
    let keep = |r: usize| dropped.map(Axis::index) != Some(r);
    let mut g = Matrix4::<f64>::zeros();
    for r in 0..4 {
        for c in 0..4 {
            if keep(r) && keep(c) {
                g[(r, c)] = (0..m).map(|i| b[(r, i)] * b[(c, i)]).sum();
            }
        }
    }
    if let Some(axis) = dropped {
        g[(axis.index(), axis.index())] = 1.0;
    }
    let inv = g.try_inverse().ok_or(Rejection::Uncontrollable {
        axis: Axis::Roll,
        detail: "B·Bᵀ is singular",
        yaw_given_up: dropped.is_some(),
    })?;
    for i in 0..m {
        for c in 0..4 {
            out[(i, c)] = if keep(c) {
                (0..4)
                    .filter(|&k| keep(k))
                    .map(|k| b[(k, i)] * inv[(k, c)])
                    .sum()
            } else {
                0.0
            };
        }
    }
    Ok(())
}

/// The Moore–Penrose right pseudo-inverse: minimum-norm u for any wrench, blind to limits.
pub struct PseudoInverse {
    m: usize,
    scales: [f64; 4],
    settings: BaselineSettings,
}

impl PseudoInverse {
    pub fn new(b0: &ActuationMatrix, settings: BaselineSettings) -> Self {
        PseudoInverse {
            m: b0.ncols(),
            scales: row_scales(b0),
            settings,
        }
    }
}

impl Method for PseudoInverse {
    fn name(&self) -> &'static str {
        "pseudo-inverse"
    }
    fn motors(&self) -> usize {
        self.m
    }
    fn solve(
        &mut self,
        b: &ActuationMatrix,
        out: &mut AllocationMatrix,
    ) -> Result<Solved, Rejection> {
        validate_input(b, self.m)?;
        validate_output(out, self.m)?;
        let dropped = axis_to_drop(b, &self.scales, self.settings.max_condition)?;
        right_pseudo_inverse(b, dropped, out)?;
        Ok(Solved {
            dropped,
            envelope: measured_envelope(out, dropped, self.settings.hover_thrust_n),
        })
    }
}

/// Eq. 31, A = sign(Bᵀ), each column scaled so that diag(B·A) = 1. Off the diagonal B·A is
/// whatever the signs give: zero for a symmetric vehicle, cross-coupling after a failure.
pub struct SignTranspose {
    m: usize,
    scales: [f64; 4],
    settings: BaselineSettings,
}

impl SignTranspose {
    pub fn new(b0: &ActuationMatrix, settings: BaselineSettings) -> Self {
        SignTranspose {
            m: b0.ncols(),
            scales: row_scales(b0),
            settings,
        }
    }
}

impl Method for SignTranspose {
    fn name(&self) -> &'static str {
        "sign(B^T)"
    }
    fn motors(&self) -> usize {
        self.m
    }
    fn solve(
        &mut self,
        b: &ActuationMatrix,
        out: &mut AllocationMatrix,
    ) -> Result<Solved, Rejection> {
        validate_input(b, self.m)?;
        validate_output(out, self.m)?;
        let dropped = axis_to_drop(b, &self.scales, self.settings.max_condition)?;
        for c in 0..4 {
            let tiny = 1e-9 * self.scales[c];
            let mut diag = 0.0;
            for i in 0..self.m {
                let v = b[(c, i)];
                let s = if v > tiny {
                    1.0
                } else if v < -tiny {
                    -1.0
                } else {
                    0.0
                };
                out[(i, c)] = s;
                diag += v * s;
            }
            if dropped.map(Axis::index) == Some(c) {
                out.column_mut(c).fill(0.0);
                continue;
            }
            if !(diag > 0.0) {
                return Err(Rejection::Uncontrollable {
                    axis: Axis::ALL[c],
                    detail: "sign(Bᵀ) gives no authority",
                    yaw_given_up: dropped.is_some(),
                });
            }
            out.column_mut(c).scale_mut(1.0 / diag);
        }
        Ok(Solved {
            dropped,
            envelope: measured_envelope(out, dropped, self.settings.hover_thrust_n),
        })
    }
}

/// PX4's approach: a motor whose effectiveness fell below `failed_below` of nominal is taken
/// out (its column of B set to zero) and the rest re-inverted by the pseudo-inverse.
pub struct Px4Reinvert {
    m: usize,
    scales: [f64; 4],
    settings: BaselineSettings,
    failed_below: f64,
    b0_column_norm: [f64; crate::model::MAX_MOTORS],
    masked: ActuationMatrix,
}

impl Px4Reinvert {
    pub fn new(b0: &ActuationMatrix, settings: BaselineSettings, failed_below: f64) -> Self {
        let scales = row_scales(b0);
        let mut b0_column_norm = [0.0; crate::model::MAX_MOTORS];
        for (i, norm) in b0_column_norm.iter_mut().enumerate().take(b0.ncols()) {
            *norm = scaled_norm(b0, &scales, i);
        }
        Px4Reinvert {
            m: b0.ncols(),
            scales,
            settings,
            failed_below,
            b0_column_norm,
            masked: b0.clone(),
        }
    }
}

fn scaled_norm(b: &ActuationMatrix, scales: &[f64; 4], i: usize) -> f64 {
    (0..4)
        .map(|r| (b[(r, i)] / scales[r]).powi(2))
        .sum::<f64>()
        .sqrt()
}

impl Method for Px4Reinvert {
    fn name(&self) -> &'static str {
        "PX4 zero-and-reinvert"
    }
    fn motors(&self) -> usize {
        self.m
    }
    fn solve(
        &mut self,
        b: &ActuationMatrix,
        out: &mut AllocationMatrix,
    ) -> Result<Solved, Rejection> {
        validate_input(b, self.m)?;
        validate_output(out, self.m)?;
        if self.m > crate::model::MAX_MOTORS {
            return Err(Rejection::WrongMotorCount {
                expected: crate::model::MAX_MOTORS,
                got: self.m,
            });
        }
        self.masked.copy_from(b);
        for i in 0..self.m {
            if scaled_norm(b, &self.scales, i) < self.failed_below * self.b0_column_norm[i] {
                self.masked.column_mut(i).fill(0.0);
            }
        }
        let dropped = axis_to_drop(&self.masked, &self.scales, self.settings.max_condition)?;
        right_pseudo_inverse(&self.masked, dropped, out)?;
        Ok(Solved {
            dropped,
            envelope: measured_envelope(out, dropped, self.settings.hover_thrust_n),
        })
    }
}
