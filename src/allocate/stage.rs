//! The allocation stage of the pipeline: motor effectiveness η̂ in (from the estimator), a
//! checked factor table for `Motors_dynamic:load_factors` out (to the uplink).
//!
//! B = B0·diag(η̂) (paper eq. 4) → [`Allocator`] (eq. 32–33 and the checks) → F = A·diag(k)
//! with the stock table's per-axis gains k (`factors`). A plain synchronous struct sized at
//! construction: the tokio task that owns it only moves η̂ in and tables out.

use crate::model::FactorTable;

use super::factors::{keep_failed_rows_nominal, table_for, AxisGains, FactorError};
use super::{
    ActuationMatrix, Allocator, AllocatorSettings, Decision, MaxAuthority, ProgramSettings,
    Rejection,
};

/// Settings of the stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageSettings {
    pub program: ProgramSettings,
    pub allocator: AllocatorSettings,
    /// Paper §IV-A: keep the rows of failed motors at their nominal factors so the failure stays
    /// excited for the ℓ1 identification.
    pub persistent_excitation: bool,
    /// A motor counts as failed (for `persistent_excitation`) when η̂ is below this.
    pub failed_below: f64,
}

impl Default for StageSettings {
    fn default() -> Self {
        StageSettings {
            program: ProgramSettings::default(),
            allocator: AllocatorSettings::default(),
            persistent_excitation: true,
            failed_below: 0.5,
        }
    }
}

/// Why the stage could not be set up.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum StageError {
    #[error("allocation program set-up failed: {0}")]
    Program(Rejection),
    #[error("nominal factor table unusable: {0}")]
    Factors(FactorError),
}

/// What one step produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageOutput {
    /// What the allocator did with this η̂.
    pub decision: Decision,
    /// The table in force: new when `decision.is_new()`, else the last good one, and the stock
    /// nominal table before any allocation passed.
    pub table: FactorTable,
    /// Motors treated as failed (bit i = motor i+1), η̂ below `failed_below`.
    pub failed_mask: u16,
}

/// η̂ → checked factor table.
pub struct AllocationStage {
    settings: StageSettings,
    b0: ActuationMatrix,
    b: ActuationMatrix,
    allocator: Allocator<MaxAuthority>,
    gains: AxisGains,
    nominal_table: FactorTable,
    table: FactorTable,
}

impl AllocationStage {
    /// `b0` and `nominal_table` as `model::Vehicle::b0()` and `nominal_factors()` give them.
    pub fn new(
        b0: &ActuationMatrix,
        nominal_table: &FactorTable,
        settings: StageSettings,
    ) -> Result<Self, StageError> {
        let program = MaxAuthority::new(b0, settings.program).map_err(StageError::Program)?;
        let gains = AxisGains::of(b0, nominal_table).map_err(StageError::Factors)?;
        let nominal = program.nominal().clone();
        Ok(AllocationStage {
            settings,
            b0: b0.clone(),
            b: b0.clone(),
            allocator: Allocator::new(program, Some(nominal), settings.allocator),
            gains,
            nominal_table: *nominal_table,
            table: *nominal_table,
        })
    }

    /// One allocation for effectiveness `eta` (one entry per motor, 0 = dead, 1 = nominal).
    pub fn step(&mut self, eta: &[f64]) -> StageOutput {
        let m = self.b0.ncols();
        let mut failed_mask = 0u16;
        let reject = |me: &Self, r: Rejection, failed_mask: u16| StageOutput {
            decision: if me.allocator.current().is_some() {
                Decision::KeptLastGood(r)
            } else {
                Decision::NoAllocation(r)
            },
            table: me.table,
            failed_mask,
        };
        if eta.len() != m {
            return reject(
                self,
                Rejection::WrongMotorCount {
                    expected: m,
                    got: eta.len(),
                },
                0,
            );
        }
        for (i, &e) in eta.iter().enumerate() {
            if !e.is_finite() {
                return reject(
                    self,
                    Rejection::NonFiniteInput {
                        row: 0,
                        motor: i,
                        value: e,
                    },
                    0,
                );
            }
            // η ∈ [0,1] by definition (eq. 4); the estimator projects onto it, this only guards.
            let e = e.clamp(0.0, 1.0);
            if e < self.settings.failed_below {
                failed_mask |= 1 << i;
            }
            for r in 0..4 {
                self.b[(r, i)] = self.b0[(r, i)] * e;
            }
        }
        let decision = self.allocator.step(&self.b);
        if let (true, Some(current)) = (decision.is_new(), self.allocator.current()) {
            let table = table_for(&current.a, &self.gains).and_then(|mut t| {
                if self.settings.persistent_excitation {
                    keep_failed_rows_nominal(&mut t, &self.nominal_table, failed_mask)?;
                }
                Ok(t)
            });
            match table {
                Ok(t) => self.table = t,
                // The table in force stays the last one that converted.
                Err(e) => return reject(self, Rejection::Factors(e), failed_mask),
            }
        }
        StageOutput {
            decision,
            table: self.table,
            failed_mask,
        }
    }

    pub fn allocator(&self) -> &Allocator<MaxAuthority> {
        &self.allocator
    }

    pub fn gains(&self) -> &AxisGains {
        &self.gains
    }
}
