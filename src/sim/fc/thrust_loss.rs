//! ArduCopter's thrust-loss check (ArduCopter/crash_check.cpp `thrust_loss_check`): thrust boost
//! turns on only after 1 s in which, every loop, the lean-angle target is under 15°, throttle is
//! at 90 % or more (or the mixer hit its upper limit) and above 25 %, the vehicle is descending,
//! and the attitude error is under 30°. A hovering octocopter that loses a motor holds altitude
//! and never meets it.

const ANGLE_MAX_RAD: f64 = 15.0 * std::f64::consts::PI / 180.0;
const THROTTLE_MAX: f64 = 0.9;
const ANGLE_ERROR_MAX_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;
const TRIGGER_S: f64 = 1.0;

#[derive(Clone, Copy, Debug, Default)]
pub struct ThrustLossCheck {
    counter: u32,
}

/// What the check looks at each loop.
#[derive(Clone, Copy, Debug)]
pub struct ThrustLossInput {
    pub boost_active: bool,
    pub target_roll_rad: f64,
    pub target_pitch_rad: f64,
    pub throttle_in: f64,
    pub throttle_upper_limit: bool,
    pub climb_rate_mps: f64,
    pub att_error_rad: f64,
}

impl ThrustLossCheck {
    /// One loop at `loop_rate_hz`; true when thrust boost should be switched on now.
    pub fn update(&mut self, i: &ThrustLossInput, loop_rate_hz: f64) -> bool {
        if i.boost_active {
            return false;
        }
        let level =
            i.target_roll_rad.powi(2) + i.target_pitch_rad.powi(2) <= ANGLE_MAX_RAD * ANGLE_MAX_RAD;
        let high = i.throttle_in >= THROTTLE_MAX || i.throttle_upper_limit;
        let ok = level
            && high
            && i.throttle_in >= 0.25
            && i.climb_rate_mps < 0.0
            && i.att_error_rad < ANGLE_ERROR_MAX_RAD;
        if !ok {
            self.counter = 0;
            return false;
        }
        self.counter += 1;
        if self.counter as f64 >= TRIGGER_S * loop_rate_hz {
            self.counter = 0;
            return true;
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn descending_at_full_throttle() -> ThrustLossInput {
        ThrustLossInput {
            boost_active: false,
            target_roll_rad: 0.05,
            target_pitch_rad: 0.0,
            throttle_in: 0.95,
            throttle_upper_limit: false,
            climb_rate_mps: -0.5,
            att_error_rad: 0.1,
        }
    }

    #[test]
    fn triggers_after_one_second_and_not_in_level_hover() {
        let mut c = ThrustLossCheck::default();
        let i = descending_at_full_throttle();
        let fired: Vec<bool> = (0..400).map(|_| c.update(&i, 400.0)).collect();
        assert!(!fired[..399].iter().any(|&f| f) && fired[399]);
        // Holding altitude (no descent) at the same throttle never triggers.
        let mut c = ThrustLossCheck::default();
        let hover = ThrustLossInput {
            climb_rate_mps: 0.0,
            ..i
        };
        assert!(!(0..4000).any(|_| c.update(&hover, 400.0)));
        // 60 % throttle never triggers.
        let mut c = ThrustLossCheck::default();
        let low = ThrustLossInput {
            throttle_in: 0.6,
            ..i
        };
        assert!(!(0..4000).any(|_| c.update(&low, 400.0)));
    }
}
