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
//!
//! When the wrapped method gave yaw up for lack of two-sided authority while the healthy
//! motors still span all four axes (a hexa-X PNPNPN after any single failure: holding zero yaw
//! moment pins the opposite rotor at zero thrust, so yaw is left in one direction only), the
//! same column is put in at the lowest priority instead of a zero one. The kept columns keep
//! their yaw coupling (cancelling it would make roll one-sided instead), and ArduPilot's mixer
//! already limits yaw to the headroom roll, pitch and thrust leave. The envelope records the
//! two one-sided extents. With the four rows not independent (a quad-X on three rotors) the
//! column stays zero.

use super::baselines::right_pseudo_inverse;
use super::controllability::{conditions, row_scales};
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
        let lowest_priority = solved.dropped == Some(Axis::Yaw);
        // The program's own bound for giving yaw up by rank: past it the four rows are not
        // independent and no yaw column exists.
        let max_condition = super::ProgramSettings::default().max_condition;
        if lowest_priority && conditions(b, &row_scales(b)).0 > max_condition {
            return Ok(solved);
        }
        // Only yaw is ever dropped, so the yaw column is computed on all four rows.
        right_pseudo_inverse(b, None, &mut self.scratch)?;
        let yaw = Axis::Yaw.index();
        for i in 0..out.nrows() {
            out[(i, yaw)] = self.scratch[(i, yaw)];
        }
        let reach = attainable(out, solved.envelope.hover_thrust_n, 0.0);
        if lowest_priority {
            solved.envelope.yaw_one_sided_nm =
                Some([reach.positive_nm[yaw - 1], reach.negative_nm[yaw - 1]]);
        } else {
            solved.envelope.torque_nm[yaw - 1] = reach.symmetric_nm(Axis::Yaw);
        }
        Ok(solved)
    }

    fn set_time_limit(&mut self, seconds: f64) -> Result<(), ProgramError> {
        self.inner.set_time_limit(seconds)
    }
}
