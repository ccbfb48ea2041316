//! The checked allocation step: run a method, check what it gave, keep the last good one.
//!
//! `step` is the only way an allocation reaches the rest of the program. It never hands on a
//! matrix that failed a check, and it says in its [`Decision`] what happened. Workspaces are
//! sized at construction, so a step allocates nothing beyond what the method itself does.

use super::checks::{check, CheckSettings};
use super::{ActuationMatrix, Allocation, AllocationMatrix, Axis, Method, Rejection};

/// What a step did with the new actuation matrix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Decision {
    /// A new allocation for all four axes passed every check and is now current.
    Applied,
    /// A new allocation passed every check on the axes kept; this axis was given up.
    DroppedAxis(Axis),
    /// The new allocation was refused; the previous good one stays current.
    KeptLastGood(Rejection),
    /// The new allocation was refused and there is no earlier good one.
    NoAllocation(Rejection),
}

impl Decision {
    /// Whether this step made a new allocation current.
    pub fn is_new(&self) -> bool {
        matches!(self, Decision::Applied | Decision::DroppedAxis(_))
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AllocatorSettings {
    pub checks: CheckSettings,
}

/// A method together with its checks and the last good allocation.
pub struct Allocator<M: Method> {
    method: M,
    settings: AllocatorSettings,
    nominal: Option<AllocationMatrix>,
    candidate: AllocationMatrix,
    current: Allocation,
    has_current: bool,
}

impl<M: Method> Allocator<M> {
    /// `nominal`, when given, is the allocation the gain-ratio check compares against.
    pub fn new(method: M, nominal: Option<AllocationMatrix>, settings: AllocatorSettings) -> Self {
        let m = method.motors();
        Allocator {
            method,
            settings,
            nominal,
            candidate: AllocationMatrix::zeros(m),
            current: Allocation::zeros(m),
            has_current: false,
        }
    }

    /// One allocation for actuation matrix `b`.
    pub fn step(&mut self, b: &ActuationMatrix) -> Decision {
        match self.try_step(b) {
            Ok(None) => Decision::Applied,
            Ok(Some(axis)) => Decision::DroppedAxis(axis),
            Err(r) if self.has_current => Decision::KeptLastGood(r),
            Err(r) => Decision::NoAllocation(r),
        }
    }

    fn try_step(&mut self, b: &ActuationMatrix) -> Result<Option<Axis>, Rejection> {
        let solved = self.method.solve(b, &mut self.candidate)?;
        let report = check(
            b,
            &self.candidate,
            &solved,
            self.nominal.as_ref(),
            &self.settings.checks,
        )
        .map_err(Rejection::Check)?;
        self.current.a.copy_from(&self.candidate);
        self.current.dropped = solved.dropped;
        self.current.envelope = solved.envelope;
        self.current.report = report;
        self.has_current = true;
        Ok(solved.dropped)
    }

    /// The allocation in force: the last one that passed its checks.
    pub fn current(&self) -> Option<&Allocation> {
        self.has_current.then_some(&self.current)
    }

    pub fn method(&self) -> &M {
        &self.method
    }

    pub fn method_mut(&mut self) -> &mut M {
        &mut self.method
    }
}
