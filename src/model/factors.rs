//! The mixer factor table, in the shape ArduCopter's dynamic scripting matrix takes it
//! (`Motors_dynamic:load_factors`, libraries/AP_Motors/AP_MotorsMatrix_Scripting_Dynamic.cpp).
//!
//! It is shared by the allocator that builds it, the channel that carries it to Lua, and the
//! simulated flight controller that mixes with it. Values are `f32` because that is what the
//! flight controller stores and what the Lua VM on it computes with.

/// The most motors any table may hold. ArduPilot's scripting matrix accepts up to 12 motors
/// through SERVOn_FUNCTION 33..44 on a Cube; our channel protocol shares this bound.
pub const MAX_MOTORS: usize = 12;

/// One motor's row: how much it takes of each of the four control axes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotorFactors {
    pub throttle: f32,
    pub roll: f32,
    pub pitch: f32,
    pub yaw: f32,
}

impl MotorFactors {
    pub fn is_finite(&self) -> bool {
        self.throttle.is_finite()
            && self.roll.is_finite()
            && self.pitch.is_finite()
            && self.yaw.is_finite()
    }
}

/// A whole table. Row `i` belongs to ArduPilot motor `i + 1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FactorTable {
    rows: [MotorFactors; MAX_MOTORS],
    len: usize,
}

impl FactorTable {
    /// A table of `rows`; `None` when there are more rows than `MAX_MOTORS` or none at all.
    pub fn new(rows: &[MotorFactors]) -> Option<Self> {
        if rows.is_empty() || rows.len() > MAX_MOTORS {
            return None;
        }
        let mut t = FactorTable {
            rows: [MotorFactors::default(); MAX_MOTORS],
            len: rows.len(),
        };
        t.rows[..rows.len()].copy_from_slice(rows);
        Some(t)
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn rows(&self) -> &[MotorFactors] {
        &self.rows[..self.len]
    }

    pub fn rows_mut(&mut self) -> &mut [MotorFactors] {
        &mut self.rows[..self.len]
    }

    pub fn is_finite(&self) -> bool {
        self.rows().iter().all(MotorFactors::is_finite)
    }
}
