//! Checks an allocation must pass before anything uses it.
//!
//! PX4 issue 28589 is the reason for every one of them: a near-singular re-inversion gave 50×
//! roll gains and lifted a hexacopter at idle. So: finite entries, B·A = I on the kept axes,
//! u ∈ [0,1] at every vertex of the promised envelope, and per-axis gains within a bound of
//! the nominal ones. All checks are allocation-free loops over the m × 4 matrix.

use super::{ActuationMatrix, AllocationMatrix, Axis, Solved};

/// Tolerances of the checks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CheckSettings {
    /// Largest accepted |(B·A − I)_rc| over the kept axes.
    pub residual_tolerance: f64,
    /// How far outside [0,1] a motor command may fall at an envelope vertex (solver round-off).
    pub bound_tolerance: f64,
    /// Largest accepted ratio max|A_c| / max|A0_c| of a column against the nominal allocation.
    pub max_gain_ratio: f64,
}

impl Default for CheckSettings {
    fn default() -> Self {
        CheckSettings {
            residual_tolerance: 1e-6,
            bound_tolerance: 1e-6,
            max_gain_ratio: 25.0,
        }
    }
}

/// Figures measured by a passing check, kept with the allocation for logs and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CheckReport {
    /// max |(B·A − I)_rc| over the kept rows and columns.
    pub max_residual: f64,
    /// Lowest and highest motor command over the envelope vertices.
    pub min_u: f64,
    pub max_u: f64,
    /// Largest column gain relative to the nominal allocation (1 when nominal).
    pub max_gain_ratio: f64,
    /// With yaw dropped: the largest yaw moment (N·m) per unit of kept command, |(B·A)_{Y,c}|.
    /// The vehicle will turn; this says how hard.
    pub yaw_coupling: f64,
}

/// Why a check failed.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum CheckFailure {
    #[error("allocation has {rows} motor rows but B has {cols} motor columns")]
    Shape { rows: usize, cols: usize },
    #[error(
        "allocation entry (motor {motor}, column {axis}) is {value}, expected a finite number"
    )]
    NonFinite {
        motor: usize,
        axis: Axis,
        value: f64,
    },
    #[error("B·A differs from I by {residual:e} at ({row}, {column}), tolerance {tolerance:e}")]
    Residual {
        row: Axis,
        column: Axis,
        residual: f64,
        tolerance: f64,
    },
    #[error("dropped axis {axis} has a non-zero column in A")]
    DroppedAxisNotZero { axis: Axis },
    #[error(
        "motor {motor} would be commanded {value} at an envelope vertex of {axis}, expected 0..=1"
    )]
    Bounds {
        motor: usize,
        axis: Axis,
        value: f64,
    },
    #[error("envelope is not usable: {detail}")]
    Envelope { detail: &'static str },
    #[error("{axis} gain is {ratio:.1}× nominal, limit {limit:.1}×")]
    GainRatio { axis: Axis, ratio: f64, limit: f64 },
}

fn kept(solved: &Solved, axis: Axis) -> bool {
    solved.dropped != Some(axis)
}

/// Whether `axis` has a column to check: kept, or yaw kept at the lowest priority.
fn has_column(solved: &Solved, axis: Axis) -> bool {
    kept(solved, axis) || (axis == Axis::Yaw && solved.envelope.yaw_one_sided_nm.is_some())
}

/// Runs every check on `a` for actuation `b`. `nominal`, when given, bounds the column gains.
pub fn check(
    b: &ActuationMatrix,
    a: &AllocationMatrix,
    solved: &Solved,
    nominal: Option<&AllocationMatrix>,
    settings: &CheckSettings,
) -> Result<CheckReport, CheckFailure> {
    let m = a.nrows();
    if b.ncols() != m {
        return Err(CheckFailure::Shape {
            rows: m,
            cols: b.ncols(),
        });
    }
    let mut report = CheckReport {
        min_u: f64::INFINITY,
        max_u: f64::NEG_INFINITY,
        ..CheckReport::default()
    };

    for axis in Axis::ALL {
        for motor in 0..m {
            let value = a[(motor, axis.index())];
            if !value.is_finite() {
                return Err(CheckFailure::NonFinite {
                    motor: motor + 1,
                    axis,
                    value,
                });
            }
        }
    }
    if let Some(axis) = solved.dropped.filter(|&d| !has_column(solved, d)) {
        if (0..m).any(|i| a[(i, axis.index())] != 0.0) {
            return Err(CheckFailure::DroppedAxisNotZero { axis });
        }
    }

    for row in Axis::ALL {
        for column in Axis::ALL {
            if !has_column(solved, column) {
                continue;
            }
            let mut ba = 0.0;
            for i in 0..m {
                ba += b[(row.index(), i)] * a[(i, column.index())];
            }
            // A lowest-priority yaw column must still be a right inverse: it moves yaw and
            // nothing else, whatever the kept columns couple into yaw.
            if !kept(solved, row) && row != column {
                report.yaw_coupling = report.yaw_coupling.max(ba.abs());
                continue;
            }
            let residual = (ba - if row == column { 1.0 } else { 0.0 }).abs();
            if !(residual <= settings.residual_tolerance) {
                return Err(CheckFailure::Residual {
                    row,
                    column,
                    residual,
                    tolerance: settings.residual_tolerance,
                });
            }
            report.max_residual = report.max_residual.max(residual);
        }
    }

    let env = &solved.envelope;
    if !(env.thrust_max_n.is_finite() && env.thrust_max_n > 0.0) {
        return Err(CheckFailure::Envelope {
            detail: "maximum thrust is not a positive number",
        });
    }
    if !(env.hover_thrust_n.is_finite()
        && env.hover_thrust_n >= 0.0
        && env.hover_thrust_n <= env.thrust_max_n)
    {
        return Err(CheckFailure::Envelope {
            detail: "hover thrust is outside 0..=maximum thrust",
        });
    }
    if env.torque_nm.iter().any(|t| !(t.is_finite() && *t >= 0.0)) {
        return Err(CheckFailure::Envelope {
            detail: "a torque bound is negative or not finite",
        });
    }
    let lo = -settings.bound_tolerance;
    let hi = 1.0 + settings.bound_tolerance;
    let mut vertex = |axis: Axis, thrust_n: f64, torque_nm: f64| -> Result<(), CheckFailure> {
        for motor in 0..m {
            let mut u = a[(motor, 0)] * thrust_n;
            if axis != Axis::Thrust {
                u += a[(motor, axis.index())] * torque_nm;
            }
            if !(lo..=hi).contains(&u) {
                return Err(CheckFailure::Bounds {
                    motor: motor + 1,
                    axis,
                    value: u,
                });
            }
            report.min_u = report.min_u.min(u);
            report.max_u = report.max_u.max(u);
        }
        Ok(())
    };
    vertex(Axis::Thrust, env.thrust_max_n, 0.0)?;
    for axis in Axis::TORQUES {
        if kept(solved, axis) {
            let t = env.torque_nm[axis.index() - 1];
            vertex(axis, env.hover_thrust_n, t)?;
            vertex(axis, env.hover_thrust_n, -t)?;
        }
    }
    if let (false, Some([pos, neg])) = (kept(solved, Axis::Yaw), env.yaw_one_sided_nm) {
        if !(pos.is_finite() && neg.is_finite() && pos >= 0.0 && neg >= 0.0) {
            return Err(CheckFailure::Envelope {
                detail: "a one-sided yaw bound is negative or not finite",
            });
        }
        vertex(Axis::Yaw, env.hover_thrust_n, pos)?;
        vertex(Axis::Yaw, env.hover_thrust_n, -neg)?;
    }

    report.max_gain_ratio = 1.0;
    if let Some(a0) = nominal {
        for axis in Axis::ALL {
            if !has_column(solved, axis) {
                continue;
            }
            let c = axis.index();
            let peak = (0..m).fold(0.0f64, |acc, i| acc.max(a[(i, c)].abs()));
            let peak0 = (0..m).fold(0.0f64, |acc, i| acc.max(a0[(i, c)].abs()));
            if peak0 > 0.0 {
                let ratio = peak / peak0;
                if !(ratio <= settings.max_gain_ratio) {
                    return Err(CheckFailure::GainRatio {
                        axis,
                        ratio,
                        limit: settings.max_gain_ratio,
                    });
                }
                report.max_gain_ratio = report.max_gain_ratio.max(ratio);
            }
        }
    }
    Ok(report)
}
