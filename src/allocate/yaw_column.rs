//! A method whose yaw column is the minimum-norm one: A_Y = Bᵀ(B·Bᵀ)⁻¹·e_Y, every other column
//! from the wrapped method (eq. 32–33 in practice).
//!
//! Why: the columns of a right inverse are independent (B·a_c = e_c each), so the yaw column
//! can be chosen on its own. Eq. 32's yaw column is a vertex solution: after outboard motor 6
//! of the octocopter fails it puts positive yaw on rotors 4 and 5 alone. In 7.5 m/s forward
//! flight those rotors also carry the pitch trim and throttle factors up to 1.55, ArduPilot's
//! mixer runs out of yaw headroom on them, and the simulated octocopter's yaw ran away (peak
//! 51°, against 5.7° with the nominal mixer and 10° with this column: docs/demo.md,
//! `examples/forward_flight_yaw.rs`). The minimum-norm column spreads yaw over every rotor.
//!
//! The envelope's yaw extent is re-measured for the new column at the same hover thrust, so
//! the allocator's bound checks cover exactly what is handed on.

use super::baselines::right_pseudo_inverse;
use super::envelope::attainable;
use super::{ActuationMatrix, AllocationMatrix, Axis, Method, ProgramError, Rejection, Solved};

pub struct MinimumNormYaw<M: Method> {
    inner: M,
    scratch: AllocationMatrix,
}

impl<M: Method> MinimumNormYaw<M> {
    pub fn new(inner: M) -> Self {
        let m = inner.motors();
        MinimumNormYaw {
            inner,
            scratch: AllocationMatrix::zeros(m),
        }
    }

    pub fn inner(&self) -> &M {
        &self.inner
    }
}

impl<M: Method> Method for MinimumNormYaw<M> {
    fn name(&self) -> &'static str {
        "max-authority, minimum-norm yaw"
    }

    fn motors(&self) -> usize {
        self.inner.motors()
    }

    fn solve(
        &mut self,
        b: &ActuationMatrix,
        out: &mut AllocationMatrix,
    ) -> Result<Solved, Rejection> {
        let mut solved = self.inner.solve(b, out)?;
        if solved.dropped == Some(Axis::Yaw) {
            return Ok(solved);
        }
        right_pseudo_inverse(b, solved.dropped, &mut self.scratch)?;
        let yaw = Axis::Yaw.index();
        for i in 0..out.nrows() {
            out[(i, yaw)] = self.scratch[(i, yaw)];
        }
        let reach = attainable(out, solved.envelope.hover_thrust_n, 0.0);
        solved.envelope.torque_nm[yaw - 1] = reach.symmetric_nm(Axis::Yaw);
        Ok(solved)
    }

    fn set_time_limit(&mut self, seconds: f64) -> Result<(), ProgramError> {
        self.inner.set_time_limit(seconds)
    }
}
