//! ArduCopter's motor output chain: normalised thrust ↔ actuator ↔ PWM.
//!
//! Matches libraries/AP_Motors/AP_Motors_Thrust_Linearization.cpp and AP_MotorsMulticopter.cpp:
//! - `apply_thrust_curve_and_volt_scaling` inverts thrust = (1−e)·r + e·r² (e = MOT_THST_EXPO,
//!   r = throttle ratio), times the battery scale;
//! - actuator = MOT_SPIN_MIN + (MOT_SPIN_MAX − MOT_SPIN_MIN) · r;
//! - pwm = MOT_PWM_MIN + (MOT_PWM_MAX − MOT_PWM_MIN) · actuator.
//!
//! The project's `u` (CONVENTIONS.md) is the *thrust* fraction on the left of that chain.

use serde::Deserialize;

/// The MOT_* parameters that shape the output, with ArduCopter's defaults.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputChain {
    /// MOT_PWM_MIN, µs.
    #[serde(default = "d_pwm_min")]
    pub pwm_min_us: f64,
    /// MOT_PWM_MAX, µs.
    #[serde(default = "d_pwm_max")]
    pub pwm_max_us: f64,
    /// MOT_SPIN_MIN: actuator fraction at zero thrust once flying.
    #[serde(default = "d_spin_min")]
    pub spin_min: f64,
    /// MOT_SPIN_MAX: actuator fraction at full thrust.
    #[serde(default = "d_spin_max")]
    pub spin_max: f64,
    /// MOT_SPIN_ARM: actuator fraction when armed on the ground.
    #[serde(default = "d_spin_arm")]
    pub spin_arm: f64,
    /// MOT_THST_EXPO.
    #[serde(default = "d_expo")]
    pub thrust_expo: f64,
    /// MOT_THST_HOVER: thrust fraction at hover.
    #[serde(default = "d_hover")]
    pub thrust_hover: f64,
    /// MOT_YAW_HEADROOM, in thousandths of the output range.
    #[serde(default = "d_headroom")]
    pub yaw_headroom: f64,
    /// MOT_BAT_VOLT_MAX (0 disables voltage scaling, ArduCopter's default).
    #[serde(default)]
    pub bat_volt_max_v: f64,
    /// MOT_BAT_VOLT_MIN.
    #[serde(default)]
    pub bat_volt_min_v: f64,
}

fn d_pwm_min() -> f64 {
    1000.0
}
fn d_pwm_max() -> f64 {
    2000.0
}
fn d_spin_min() -> f64 {
    0.15
}
fn d_spin_max() -> f64 {
    0.95
}
fn d_spin_arm() -> f64 {
    0.10
}
fn d_expo() -> f64 {
    0.65
}
fn d_hover() -> f64 {
    0.35
}
fn d_headroom() -> f64 {
    200.0
}

impl Default for OutputChain {
    fn default() -> Self {
        OutputChain {
            pwm_min_us: d_pwm_min(),
            pwm_max_us: d_pwm_max(),
            spin_min: d_spin_min(),
            spin_max: d_spin_max(),
            spin_arm: d_spin_arm(),
            thrust_expo: d_expo(),
            thrust_hover: d_hover(),
            yaw_headroom: d_headroom(),
            bat_volt_max_v: 0.0,
            bat_volt_min_v: 0.0,
        }
    }
}

/// Battery compensation state (AP_Motors_Thrust_Linearization::update_lift_max_from_batt_voltage),
/// here without the 0.5 Hz filter: callers pass the resting voltage they want compensated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VoltageScale {
    /// Normalised thrust available at this voltage.
    pub lift_max: f64,
    /// 1 / (voltage / MOT_BAT_VOLT_MAX).
    pub battery_scale: f64,
}

impl VoltageScale {
    pub const NONE: VoltageScale = VoltageScale {
        lift_max: 1.0,
        battery_scale: 1.0,
    };
}

impl OutputChain {
    /// The expo ArduPilot uses, clamped to [−1, 1] as it does.
    fn expo(&self) -> f64 {
        self.thrust_expo.clamp(-1.0, 1.0)
    }

    /// Voltage compensation at a resting battery voltage; `NONE` when scaling is disabled or
    /// the voltage is implausible, as ArduPilot does.
    pub fn voltage_scale(&self, resting_voltage_v: f64) -> VoltageScale {
        let vmax = self.bat_volt_max_v;
        let vmin = self.bat_volt_min_v.max(vmax * 0.6);
        if vmax <= 0.0
            || self.bat_volt_min_v >= vmax
            || resting_voltage_v.is_nan()
            || resting_voltage_v < 0.25 * self.bat_volt_min_v
        {
            return VoltageScale::NONE;
        }
        let filt = resting_voltage_v.clamp(vmin, vmax) / vmax;
        let e = self.expo();
        VoltageScale {
            lift_max: filt * (1.0 - e) + e * filt * filt,
            battery_scale: 1.0 / filt,
        }
    }

    /// Thrust fraction → throttle ratio (`apply_thrust_curve_and_volt_scaling`).
    pub fn apply_thrust_curve(&self, thrust: f64, v: VoltageScale) -> f64 {
        let e = self.expo();
        if e == 0.0 {
            return v.lift_max * thrust * v.battery_scale;
        }
        let disc = (1.0 - e) * (1.0 - e) + 4.0 * e * v.lift_max * thrust;
        let ratio = ((e - 1.0) + disc.max(0.0).sqrt()) / (2.0 * e);
        (ratio * v.battery_scale).clamp(0.0, 1.0)
    }

    /// Throttle ratio → thrust fraction (`remove_thrust_curve_and_volt_scaling`).
    pub fn remove_thrust_curve(&self, ratio: f64, v: VoltageScale) -> f64 {
        let e = self.expo();
        if e == 0.0 {
            return (ratio / (v.battery_scale * v.lift_max)).clamp(0.0, 1.0);
        }
        let t = (ratio / v.battery_scale) * (2.0 * e) - (e - 1.0);
        let t = (t * t - (1.0 - e) * (1.0 - e)) / (4.0 * e * v.lift_max);
        t.clamp(0.0, 1.0)
    }

    /// Thrust fraction → actuator (`thrust_to_actuator`).
    pub fn thrust_to_actuator(&self, thrust: f64) -> f64 {
        let r = self.apply_thrust_curve(thrust.clamp(0.0, 1.0), VoltageScale::NONE);
        self.spin_min + (self.spin_max - self.spin_min) * r
    }

    /// Actuator → thrust fraction (`actuator_to_thrust`); actuators below MOT_SPIN_MIN give 0.
    pub fn actuator_to_thrust(&self, actuator: f64) -> f64 {
        let span = self.spin_max - self.spin_min;
        let r = ((actuator - self.spin_min) / span).clamp(0.0, 1.0);
        self.remove_thrust_curve(r, VoltageScale::NONE)
    }

    /// Actuator → PWM (`output_to_pwm` while armed and spooled).
    pub fn actuator_to_pwm(&self, actuator: f64) -> f64 {
        self.pwm_min_us + (self.pwm_max_us - self.pwm_min_us) * actuator
    }

    /// PWM → actuator.
    pub fn pwm_to_actuator(&self, pwm_us: f64) -> f64 {
        (pwm_us - self.pwm_min_us) / (self.pwm_max_us - self.pwm_min_us)
    }

    /// PWM → the thrust fraction `u` ArduCopter meant by it. NaN gives 0.
    pub fn pwm_to_thrust_fraction(&self, pwm_us: f64) -> f64 {
        if !pwm_us.is_finite() {
            return 0.0;
        }
        self.actuator_to_thrust(self.pwm_to_actuator(pwm_us))
    }

    /// Thrust fraction `u` → the PWM ArduCopter would output for it (u clamped to [0, 1]).
    pub fn thrust_fraction_to_pwm(&self, u: f64) -> f64 {
        let u = if u.is_finite() { u } else { 0.0 };
        self.actuator_to_pwm(self.thrust_to_actuator(u))
    }

    /// PWM when armed on the ground (MOT_SPIN_ARM).
    pub fn arm_pwm(&self) -> f64 {
        self.actuator_to_pwm(self.spin_arm)
    }

    /// PWM → throttle ratio as a motor sees it: 0 at the MOT_SPIN_MIN PWM, 1 at MOT_SPIN_MAX
    /// (the same mapping as SITL's libraries/SITL/SIM_Motor.cpp `pwm_to_command`).
    pub fn pwm_to_throttle_ratio(&self, pwm_us: f64) -> f64 {
        let lo = self.actuator_to_pwm(self.spin_min);
        let hi = self.actuator_to_pwm(self.spin_max);
        ((pwm_us - lo) / (hi - lo)).clamp(0.0, 1.0)
    }

    /// Checks the ranges ArduPilot assumes; the message says what was expected.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let all = [
            ("pwm_min_us", self.pwm_min_us),
            ("pwm_max_us", self.pwm_max_us),
            ("spin_min", self.spin_min),
            ("spin_max", self.spin_max),
            ("spin_arm", self.spin_arm),
            ("thrust_expo", self.thrust_expo),
            ("thrust_hover", self.thrust_hover),
            ("yaw_headroom", self.yaw_headroom),
            ("bat_volt_max_v", self.bat_volt_max_v),
            ("bat_volt_min_v", self.bat_volt_min_v),
        ];
        for (name, v) in all {
            if !v.is_finite() {
                return Err((name, format!("expected a finite number, got {v}")));
            }
        }
        if self.pwm_max_us <= self.pwm_min_us {
            return Err((
                "pwm_max_us",
                format!(
                    "expected more than pwm_min_us ({}), got {}",
                    self.pwm_min_us, self.pwm_max_us
                ),
            ));
        }
        if !(0.0..1.0).contains(&self.spin_min) {
            return Err((
                "spin_min",
                format!("expected 0 <= spin_min < 1, got {}", self.spin_min),
            ));
        }
        if !(self.spin_max > self.spin_min && self.spin_max <= 1.0) {
            return Err((
                "spin_max",
                format!("expected spin_min < spin_max <= 1, got {}", self.spin_max),
            ));
        }
        if !(0.0..=self.spin_min).contains(&self.spin_arm) {
            return Err((
                "spin_arm",
                format!("expected 0 <= spin_arm <= spin_min, got {}", self.spin_arm),
            ));
        }
        if !(-1.0..=1.0).contains(&self.thrust_expo) {
            return Err((
                "thrust_expo",
                format!("expected -1..1, got {}", self.thrust_expo),
            ));
        }
        if !(self.thrust_hover > 0.0 && self.thrust_hover < 1.0) {
            return Err((
                "thrust_hover",
                format!("expected 0 < thrust_hover < 1, got {}", self.thrust_hover),
            ));
        }
        if !(0.0..=1000.0).contains(&self.yaw_headroom) {
            return Err((
                "yaw_headroom",
                format!("expected 0..1000, got {}", self.yaw_headroom),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chain_round_trips_and_matches_hand_values() {
        let c = OutputChain::default();
        // thrust 0.39 with expo 0.65: r = (-0.35 + sqrt(0.1225 + 4*0.65*0.39)) / 1.3
        let r: f64 = (-0.35 + (0.1225f64 + 4.0 * 0.65 * 0.39).sqrt()) / 1.3;
        let pwm = 1000.0 + 1000.0 * (0.15 + 0.8 * r);
        assert!((c.thrust_fraction_to_pwm(0.39) - pwm).abs() < 1e-9);
        for i in 0..=100 {
            let u = i as f64 / 100.0;
            assert!((c.pwm_to_thrust_fraction(c.thrust_fraction_to_pwm(u)) - u).abs() < 1e-9);
        }
        assert_eq!(c.thrust_fraction_to_pwm(0.0), 1150.0);
        assert!((c.thrust_fraction_to_pwm(1.0) - 1950.0).abs() < 1e-9);
        assert_eq!(c.pwm_to_thrust_fraction(1100.0), 0.0);
        assert_eq!(c.pwm_to_thrust_fraction(f64::NAN), 0.0);
        assert!((c.arm_pwm() - 1100.0).abs() < 1e-9);
    }

    #[test]
    fn voltage_scaling_is_off_by_default_and_raises_output_when_the_battery_sags() {
        let mut c = OutputChain::default();
        assert_eq!(c.voltage_scale(11.0), VoltageScale::NONE);
        c.bat_volt_max_v = 12.6;
        c.bat_volt_min_v = 9.9;
        let full = c.voltage_scale(12.6);
        assert!((full.lift_max - 1.0).abs() < 1e-12 && (full.battery_scale - 1.0).abs() < 1e-12);
        let sag = c.voltage_scale(11.0);
        // The mixer divides its inputs by lift_max (compensation gain) before the curve.
        assert!(c.apply_thrust_curve(0.4 / sag.lift_max, sag) > c.apply_thrust_curve(0.4, full));
        let r = c.apply_thrust_curve(0.4, sag);
        assert!((c.remove_thrust_curve(r, sag) - 0.4).abs() < 1e-9);
    }
}
