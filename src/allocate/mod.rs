//! Control allocation: from an actuation matrix B (4 × m) to an allocation A (m × 4) with
//! B·A = I, checked before anything uses it (paper §III-C, eq. 31–33).
//!
//! Following PX4's split between effectiveness and allocation, nothing here knows where B came
//! from: the nominal B0, or B0·diag(η̂) from the estimator (eq. 4). Every method implements
//! [`Method`]; [`Allocator`] runs one, checks the result and keeps the last good allocation.

pub mod allocator;
pub mod baselines;
pub mod checks;
mod column_program;
pub mod controllability;
pub mod envelope;
pub mod factors;
pub mod program;
pub mod reference_frames;
pub mod stage;
pub mod trim;
pub mod yaw_column;

pub use allocator::{Allocator, AllocatorSettings, Decision};
pub use baselines::{BaselineSettings, PseudoInverse, Px4Reinvert, SignTranspose};
pub use checks::{CheckFailure, CheckReport, CheckSettings};
pub use envelope::{attainable, Attainable, Envelope};
pub use factors::{AxisGains, FactorError};
pub use program::{Anchor, Deviation, MaxAuthority, ProgramError, ProgramSettings};
pub use stage::{AllocationStage, StageError, StageOutput, StageSettings};
pub use yaw_column::MinimumNormYaw;

use nalgebra::{Dyn, Matrix4xX, OMatrix, U4};

/// Allocation matrix A: m × 4, wrench [thrust N, roll N·m, pitch N·m, yaw N·m] → u ∈ [0,1]^m.
pub type AllocationMatrix = OMatrix<f64, Dyn, U4>;

/// Actuation matrix B: 4 × m (CONVENTIONS.md, B0 and B = B0·diag(η)).
pub type ActuationMatrix = Matrix4xX<f64>;

/// One of the four control axes, in the row order of B.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Axis {
    Thrust,
    Roll,
    Pitch,
    Yaw,
}

impl Axis {
    pub const ALL: [Axis; 4] = [Axis::Thrust, Axis::Roll, Axis::Pitch, Axis::Yaw];
    pub const TORQUES: [Axis; 3] = [Axis::Roll, Axis::Pitch, Axis::Yaw];

    /// Row of B (and column of A) that belongs to this axis.
    pub fn index(self) -> usize {
        match self {
            Axis::Thrust => 0,
            Axis::Roll => 1,
            Axis::Pitch => 2,
            Axis::Yaw => 3,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Axis::Thrust => "thrust",
            Axis::Roll => "roll",
            Axis::Pitch => "pitch",
            Axis::Yaw => "yaw",
        }
    }
}

impl std::fmt::Display for Axis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why an allocation was refused. `Copy` so that a refusal costs no allocation.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum Rejection {
    #[error("actuation matrix has {got} motor columns, expected {expected}")]
    WrongMotorCount { expected: usize, got: usize },
    #[error(
        "actuation matrix entry (row {row}, motor {motor}) is {value}, expected a finite number"
    )]
    NonFiniteInput {
        row: usize,
        motor: usize,
        value: f64,
    },
    /// `yaw_given_up`: yaw was found not controllable and dropped first, and then `axis` failed
    /// too (a quad-X with one motor out: no static hover with two-sided roll and pitch).
    #[error("{axis} is not controllable with the remaining motors ({detail}){}", yaw_note(*.yaw_given_up))]
    Uncontrollable {
        axis: Axis,
        detail: &'static str,
        yaw_given_up: bool,
    },
    #[error("solver stopped without a solution: {0}")]
    Solver(program::ProgramError),
    #[error("allocation failed its check: {0}")]
    Check(checks::CheckFailure),
    #[error("allocation cannot become a factor table: {0}")]
    Factors(factors::FactorError),
}

fn yaw_note(yaw_given_up: bool) -> &'static str {
    if yaw_given_up {
        "; yaw is not controllable either and was given up first"
    } else {
        ""
    }
}

/// What a method produced before checking: which axes it kept and the envelope it promises.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solved {
    /// The axis given up (only yaw is ever given up; see `controllability`).
    pub dropped: Option<Axis>,
    /// Wrenches over which 0 ≤ u ≤ 1 must hold.
    pub envelope: Envelope,
}

/// An allocation method: a plain synchronous function of B with its workspace preallocated.
pub trait Method {
    /// Short name used in tables and benchmarks.
    fn name(&self) -> &'static str;

    /// Motor count this method was set up for.
    fn motors(&self) -> usize;

    /// Writes A for `b` into `out` (m × 4). A dropped axis has a zero column.
    fn solve(
        &mut self,
        b: &ActuationMatrix,
        out: &mut AllocationMatrix,
    ) -> Result<Solved, Rejection>;

    /// Bounds each later solve by `seconds` of wall clock (`f64::INFINITY`: no bound). Only a
    /// flight sets one; closed-form methods have nothing to bound.
    fn set_time_limit(&mut self, seconds: f64) -> Result<(), program::ProgramError> {
        let _ = seconds;
        Ok(())
    }
}

/// A boxed method is a method, so one allocator type can hold whichever was configured.
impl<M: Method + ?Sized> Method for Box<M> {
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn motors(&self) -> usize {
        (**self).motors()
    }
    fn solve(
        &mut self,
        b: &ActuationMatrix,
        out: &mut AllocationMatrix,
    ) -> Result<Solved, Rejection> {
        (**self).solve(b, out)
    }
    fn set_time_limit(&mut self, seconds: f64) -> Result<(), program::ProgramError> {
        (**self).set_time_limit(seconds)
    }
}

/// A checked allocation: the matrix together with what it is good for.
#[derive(Clone, Debug, PartialEq)]
pub struct Allocation {
    pub a: AllocationMatrix,
    pub dropped: Option<Axis>,
    pub envelope: Envelope,
    pub report: CheckReport,
}

impl Allocation {
    pub fn zeros(motors: usize) -> Self {
        Allocation {
            a: AllocationMatrix::zeros(motors),
            dropped: None,
            envelope: Envelope::default(),
            report: CheckReport::default(),
        }
    }
}

/// Checks that the output matrix has one row per motor.
pub fn validate_output(out: &AllocationMatrix, motors: usize) -> Result<(), Rejection> {
    if out.nrows() != motors {
        return Err(Rejection::WrongMotorCount {
            expected: motors,
            got: out.nrows(),
        });
    }
    Ok(())
}

/// Validates the shape and the entries of B. No allocation.
pub fn validate_input(b: &ActuationMatrix, motors: usize) -> Result<(), Rejection> {
    if b.ncols() != motors {
        return Err(Rejection::WrongMotorCount {
            expected: motors,
            got: b.ncols(),
        });
    }
    for motor in 0..b.ncols() {
        for row in 0..4 {
            let value = b[(row, motor)];
            if !value.is_finite() {
                return Err(Rejection::NonFiniteInput { row, motor, value });
            }
        }
    }
    Ok(())
}
