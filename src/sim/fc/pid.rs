//! AC_PID / AC_P as ArduCopter runs them (libraries/AC_PID/AC_PID.cpp `update_all`, `update_i`),
//! and the square-root controller of libraries/AP_Math/control.cpp.

use super::filters::lowpass_alpha;

/// Gains and filters of one AC_PID (the ATC_RAT_*, PSC_VEL*, PSC_ACCZ_* parameters).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PidGains {
    pub p: f64,
    pub i: f64,
    pub d: f64,
    pub ff: f64,
    pub imax: f64,
    /// Target, error and derivative filter cutoffs, Hz (0: none).
    pub filt_t_hz: f64,
    pub filt_e_hz: f64,
    pub filt_d_hz: f64,
}

#[derive(Clone, Copy, Debug)]
pub struct Pid {
    pub gains: PidGains,
    target: f64,
    error: f64,
    derivative: f64,
    integrator: f64,
    reset: bool,
}

impl Pid {
    pub fn new(gains: PidGains) -> Pid {
        Pid {
            gains,
            target: 0.0,
            error: 0.0,
            derivative: 0.0,
            integrator: 0.0,
            reset: true,
        }
    }

    /// One update. `limit` is true when the output is saturated: the integrator may then only
    /// shrink. Non-finite inputs leave the state untouched and return the last output.
    pub fn update_all(&mut self, target: f64, measurement: f64, dt_s: f64, limit: bool) -> f64 {
        if !(target.is_finite() && measurement.is_finite()) {
            return self.output();
        }
        if self.reset {
            self.reset = false;
            self.target = target;
            self.error = target - measurement;
            self.derivative = 0.0;
        } else {
            let last = self.error;
            self.target += lowpass_alpha(dt_s, self.gains.filt_t_hz) * (target - self.target);
            self.error += lowpass_alpha(dt_s, self.gains.filt_e_hz)
                * ((self.target - measurement) - self.error);
            if dt_s > 0.0 {
                let d = (self.error - last) / dt_s;
                self.derivative +=
                    lowpass_alpha(dt_s, self.gains.filt_d_hz) * (d - self.derivative);
            }
        }
        if self.gains.i != 0.0 && dt_s > 0.0 {
            let unwinding = (self.integrator > 0.0 && self.error < 0.0)
                || (self.integrator < 0.0 && self.error > 0.0);
            if !limit || unwinding {
                self.integrator = (self.integrator + self.error * self.gains.i * dt_s)
                    .clamp(-self.gains.imax, self.gains.imax);
            }
        } else {
            self.integrator = 0.0;
        }
        self.output()
    }

    fn output(&self) -> f64 {
        self.error * self.gains.p
            + self.integrator
            + self.derivative * self.gains.d
            + self.target * self.gains.ff
    }

    pub fn integrator(&self) -> f64 {
        self.integrator
    }

    pub fn error(&self) -> f64 {
        self.error
    }

    pub fn set_integrator(&mut self, i: f64) {
        self.integrator = i.clamp(-self.gains.imax, self.gains.imax);
    }
}

/// `sqrt_controller`: proportional near zero, square-root (constant deceleration
/// `second_ord_lim`) far from it, never overshooting zero within one step.
pub fn sqrt_controller(error: f64, p: f64, second_ord_lim: f64, dt_s: f64) -> f64 {
    let rate = if second_ord_lim <= 0.0 {
        error * p
    } else if p == 0.0 {
        error.signum() * (2.0 * second_ord_lim * error.abs()).sqrt()
    } else {
        let linear = second_ord_lim / (p * p);
        if error > linear {
            (2.0 * second_ord_lim * (error - linear / 2.0)).sqrt()
        } else if error < -linear {
            -(2.0 * second_ord_lim * (-error - linear / 2.0)).sqrt()
        } else {
            error * p
        }
    };
    if dt_s > 0.0 {
        rate.clamp(-error.abs() / dt_s, error.abs() / dt_s)
    } else {
        rate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sqrt_controller_is_linear_then_square_root() {
        assert!((sqrt_controller(0.1, 4.5, 9.6, 0.0025) - 0.45).abs() < 1e-12);
        let lin = 9.6 / (4.5f64 * 4.5);
        let e = 1.0;
        assert!(
            (sqrt_controller(e, 4.5, 9.6, 0.0025) - (2.0 * 9.6 * (e - lin / 2.0)).sqrt()).abs()
                < 1e-12
        );
        assert!(
            (sqrt_controller(-e, 4.5, 9.6, 0.0025) + (2.0 * 9.6 * (e - lin / 2.0)).sqrt()).abs()
                < 1e-12
        );
        // Never more than the error in one step.
        assert!((sqrt_controller(1e-4, 4.5, 9.6, 0.1) - 4.5e-4).abs() < 1e-12);
        assert!((sqrt_controller(1e-4, 100.0, 0.0, 0.1) - 1e-3).abs() < 1e-12);
    }

    #[test]
    fn integrator_only_unwinds_when_limited() {
        let g = PidGains {
            p: 1.0,
            i: 10.0,
            d: 0.0,
            ff: 0.0,
            imax: 0.5,
            filt_t_hz: 0.0,
            filt_e_hz: 0.0,
            filt_d_hz: 0.0,
        };
        let mut pid = Pid::new(g);
        pid.update_all(1.0, 0.0, 0.01, false);
        assert!((pid.integrator() - 0.1).abs() < 1e-12);
        pid.update_all(1.0, 0.0, 0.01, true);
        assert!((pid.integrator() - 0.1).abs() < 1e-12);
        pid.update_all(-1.0, 0.0, 0.01, true);
        assert!((pid.integrator() - 0.0).abs() < 1e-12);
        for _ in 0..100 {
            pid.update_all(1.0, 0.0, 0.01, false);
        }
        assert_eq!(pid.integrator(), 0.5);
        let out = pid.update_all(f64::NAN, 0.0, 0.01, false);
        assert!(out.is_finite());
    }
}
