//! Allocation → the factor table of ArduCopter's dynamic scripting matrix.
//!
//! `Motors_dynamic:load_factors` copies the roll, pitch, yaw and throttle arrays as they are
//! (AP_MotorsMatrix_Scripting_Dynamic.cpp, a memcpy), and `init` does not normalise either.
//! AP_MotorsMatrix::output_armed_stabilizing then mixes, below saturation,
//!   u_i = throttle·F_T,i + roll·F_R,i + pitch·F_P,i + yaw·F_Y,i,
//! with roll/pitch/yaw inputs from the attitude controller in ±1 and throttle in 0..1; in
//! saturation it limits yaw first, then scales roll+pitch+yaw together (rpy_scale) and moves
//! the throttle, so the factors' ratios are what survive. A built-in frame is normalised by
//! AP_MotorsMatrix::normalise_rpy_factors (|roll|,|pitch|,|yaw| ≤ 0.5, throttle ≤ 1 and ≥ 0)
//! and the stock attitude gains are tuned to that scaling.
//!
//! So: the nominal table is normalised the same way, which fixes one gain per axis, k_c =
//! (B0·F0)_cc (newtons or newton-metres per unit of mixer input). A post-failure table is
//! F = A·diag(k): B·F = B·A·diag(k) = diag(k) = B0·F0 on the diagonal, each axis keeping its
//! nominal gain even where a factor passes 0.5.

use crate::model::{FactorTable, MotorFactors, MAX_MOTORS};

use super::{ActuationMatrix, AllocationMatrix, Axis};

#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum FactorError {
    #[error("allocation has {got} motors, a factor table holds 1..={max}")]
    MotorCount { got: usize, max: usize },
    #[error("actuation matrix has {b} motors but the table has {table}")]
    Mismatch { b: usize, table: usize },
    #[error("factor of motor {motor} on {axis} is {value}, expected a finite number")]
    NonFinite {
        motor: usize,
        axis: Axis,
        value: f64,
    },
    #[error("nominal table gives {axis} a gain of {gain}, expected a positive number")]
    NoAuthority { axis: Axis, gain: f64 },
}

/// Wrench per unit of mixer input on each axis: thrust N per unit throttle, then N·m per unit
/// roll, pitch and yaw input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisGains {
    pub per_unit: [f64; 4],
    /// Largest off-diagonal |(B0·F0)_rc| relative to the diagonal: 0 for a symmetric frame.
    pub nominal_coupling: f64,
}

fn factor(row: &MotorFactors, axis: Axis) -> f32 {
    match axis {
        Axis::Thrust => row.throttle,
        Axis::Roll => row.roll,
        Axis::Pitch => row.pitch,
        Axis::Yaw => row.yaw,
    }
}

impl AxisGains {
    /// k_c = (B0·F0)_cc for the nominal table F0.
    pub fn of(b0: &ActuationMatrix, nominal: &FactorTable) -> Result<Self, FactorError> {
        if b0.ncols() != nominal.len() {
            return Err(FactorError::Mismatch {
                b: b0.ncols(),
                table: nominal.len(),
            });
        }
        let mut bf = [[0.0f64; 4]; 4];
        for (r, bf_row) in bf.iter_mut().enumerate() {
            for c in Axis::ALL {
                bf_row[c.index()] = nominal
                    .rows()
                    .iter()
                    .enumerate()
                    .map(|(i, row)| b0[(r, i)] * f64::from(factor(row, c)))
                    .sum();
            }
        }
        let mut per_unit = [0.0; 4];
        for axis in Axis::ALL {
            let gain = bf[axis.index()][axis.index()];
            if !(gain > 0.0 && gain.is_finite()) {
                return Err(FactorError::NoAuthority { axis, gain });
            }
            per_unit[axis.index()] = gain;
        }
        let mut nominal_coupling = 0.0f64;
        for (r, bf_row) in bf.iter().enumerate() {
            for (c, v) in bf_row.iter().enumerate() {
                if r != c {
                    nominal_coupling = nominal_coupling.max(v.abs() / per_unit[c]);
                }
            }
        }
        Ok(AxisGains {
            per_unit,
            nominal_coupling,
        })
    }
}

fn check_len(m: usize) -> Result<(), FactorError> {
    if m == 0 || m > MAX_MOTORS {
        return Err(FactorError::MotorCount {
            got: m,
            max: MAX_MOTORS,
        });
    }
    Ok(())
}

fn to_f32(value: f64, motor: usize, axis: Axis) -> Result<f32, FactorError> {
    let v = value as f32;
    if !v.is_finite() {
        return Err(FactorError::NonFinite {
            motor: motor + 1,
            axis,
            value,
        });
    }
    Ok(v)
}

/// The nominal table from a nominal allocation, scaled as AP_MotorsMatrix::normalise_rpy_factors
/// scales a built-in frame: each torque column to a largest magnitude of 0.5, the throttle
/// column to a largest value of 1 with negative entries clamped to 0.
pub fn normalised_table(a0: &AllocationMatrix) -> Result<FactorTable, FactorError> {
    let m = a0.nrows();
    check_len(m)?;
    for i in 0..m {
        for axis in Axis::ALL {
            to_f32(a0[(i, axis.index())], i, axis)?;
        }
    }
    let mut peak = [0.0f64; 4];
    for i in 0..m {
        peak[0] = peak[0].max(a0[(i, 0)].max(0.0));
        for (c, p) in peak.iter_mut().enumerate().skip(1) {
            *p = p.max(a0[(i, c)].abs());
        }
    }
    let mut rows = [MotorFactors::default(); MAX_MOTORS];
    for (i, row) in rows.iter_mut().enumerate().take(m) {
        let scaled = |c: usize, full: f64| {
            if peak[c] > 0.0 {
                full * a0[(i, c)] / peak[c]
            } else {
                0.0
            }
        };
        row.throttle = to_f32(scaled(0, 1.0).max(0.0), i, Axis::Thrust)?;
        row.roll = to_f32(scaled(1, 0.5), i, Axis::Roll)?;
        row.pitch = to_f32(scaled(2, 0.5), i, Axis::Pitch)?;
        row.yaw = to_f32(scaled(3, 0.5), i, Axis::Yaw)?;
    }
    FactorTable::new(&rows[..m]).ok_or(FactorError::MotorCount {
        got: m,
        max: MAX_MOTORS,
    })
}

/// F = A·diag(k): the table that gives each axis the nominal gain k under the new B.
/// A dropped axis (zero column of A) gets zero factors, which the mixer skips.
pub fn table_for(a: &AllocationMatrix, gains: &AxisGains) -> Result<FactorTable, FactorError> {
    let m = a.nrows();
    check_len(m)?;
    let mut rows = [MotorFactors::default(); MAX_MOTORS];
    for (i, row) in rows.iter_mut().enumerate().take(m) {
        row.throttle = to_f32(a[(i, 0)] * gains.per_unit[0], i, Axis::Thrust)?;
        row.roll = to_f32(a[(i, 1)] * gains.per_unit[1], i, Axis::Roll)?;
        row.pitch = to_f32(a[(i, 2)] * gains.per_unit[2], i, Axis::Pitch)?;
        row.yaw = to_f32(a[(i, 3)] * gains.per_unit[3], i, Axis::Yaw)?;
    }
    FactorTable::new(&rows[..m]).ok_or(FactorError::MotorCount {
        got: m,
        max: MAX_MOTORS,
    })
}

/// The paper's option (§IV-A): the rows of the motors in `failed_mask` (bit i = motor i+1)
/// are put back to their nominal factors, so the failed motor keeps being commanded and the
/// ℓ1 failure identification keeps seeing it (persistent excitation). With η_i = 0 its column
/// of B is zero, so this changes nothing in B·F.
pub fn keep_failed_rows_nominal(
    table: &mut FactorTable,
    nominal: &FactorTable,
    failed_mask: u16,
) -> Result<(), FactorError> {
    if table.len() != nominal.len() {
        return Err(FactorError::Mismatch {
            b: nominal.len(),
            table: table.len(),
        });
    }
    for (i, row) in table.rows_mut().iter_mut().enumerate() {
        if failed_mask & (1 << i) != 0 {
            *row = nominal.rows()[i];
        }
    }
    Ok(())
}
