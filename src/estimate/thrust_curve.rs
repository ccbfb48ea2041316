//! PWM → normalised thrust, ArduCopter's output chain run backwards.
//!
//! Matches libraries/AP_Motors/AP_Motors_Thrust_Linearization.cpp and AP_MotorsMulticopter.cpp:
//! thrust u ∈ [0,1] → throttle ratio r by the MOT_THST_EXPO curve, then
//! actuator = MOT_SPIN_MIN + (MOT_SPIN_MAX − MOT_SPIN_MIN)·r, then
//! pwm = MOT_PWM_MIN + (MOT_PWM_MAX − MOT_PWM_MIN)·actuator.
//! Battery-voltage compensation is left out: at the nominal voltage lift_max = 1.

/// Anything that turns a commanded PWM into a thrust fraction u ∈ [0,1].
/// The vehicle model's output chain implements it too; this crate-local curve is the default.
pub trait PwmToThrust {
    fn thrust_fraction(&self, pwm_us: f64) -> f64;
}

/// The MOT_* parameters that shape the curve.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct MotThrustCurve {
    pub pwm_min_us: f64,
    pub pwm_max_us: f64,
    pub spin_min: f64,
    pub spin_max: f64,
    pub thst_expo: f64,
}

impl Default for MotThrustCurve {
    /// ArduCopter's defaults (MOT_PWM_MIN/MAX 1000/2000, MOT_SPIN_MIN 0.15, MOT_SPIN_MAX 0.95,
    /// MOT_THST_EXPO 0.65).
    fn default() -> Self {
        MotThrustCurve {
            pwm_min_us: 1000.0,
            pwm_max_us: 2000.0,
            spin_min: 0.15,
            spin_max: 0.95,
            thst_expo: 0.65,
        }
    }
}

impl MotThrustCurve {
    /// Forward direction, u → PWM (used by tests and the simulator side).
    pub fn pwm_us(&self, thrust_fraction: f64) -> f64 {
        let u = thrust_fraction.clamp(0.0, 1.0);
        let e = self.thst_expo;
        let ratio = if e.abs() < 1e-6 {
            u
        } else {
            ((e - 1.0) + ((1.0 - e) * (1.0 - e) + 4.0 * e * u).max(0.0).sqrt()) / (2.0 * e)
        };
        let actuator = self.spin_min + (self.spin_max - self.spin_min) * ratio;
        self.pwm_min_us + (self.pwm_max_us - self.pwm_min_us) * actuator
    }
}

impl PwmToThrust for MotThrustCurve {
    fn thrust_fraction(&self, pwm_us: f64) -> f64 {
        let span = self.pwm_max_us - self.pwm_min_us;
        let spin_span = self.spin_max - self.spin_min;
        if !(span > 0.0 && spin_span > 0.0 && pwm_us.is_finite()) {
            return 0.0;
        }
        let actuator = (pwm_us - self.pwm_min_us) / span;
        // Below MOT_SPIN_MIN the rotor idles or stops: no thrust in ArduPilot's model.
        let ratio = ((actuator - self.spin_min) / spin_span).clamp(0.0, 1.0);
        let e = self.thst_expo;
        ((1.0 - e) * ratio + e * ratio * ratio).clamp(0.0, 1.0)
    }
}

/// The vehicle model's own chain (src/model/output_chain.rs) is the one to use when a vehicle
/// file is loaded; `MotThrustCurve` stays for callers that only have MOT_* values.
impl PwmToThrust for crate::model::OutputChain {
    fn thrust_fraction(&self, pwm_us: f64) -> f64 {
        self.pwm_to_thrust_fraction(pwm_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pwm_round_trips_through_the_expo_curve() {
        let c = MotThrustCurve::default();
        for k in 0..=20 {
            let u = k as f64 / 20.0;
            let back = c.thrust_fraction(c.pwm_us(u));
            assert!((back - u).abs() < 1e-9, "u {u} came back as {back}");
        }
        assert_eq!(c.thrust_fraction(1000.0), 0.0);
        assert_eq!(c.thrust_fraction(f64::NAN), 0.0);
        assert!((c.pwm_us(0.0) - 1150.0).abs() < 1e-9);
        assert!((c.pwm_us(1.0) - 1950.0).abs() < 1e-9);
    }
}
