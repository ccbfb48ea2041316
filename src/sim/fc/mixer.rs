//! ArduCopter's matrix mixer: libraries/AP_Motors/AP_MotorsMatrix.cpp `output_armed_stabilizing`,
//! `check_for_failed_motor` and `output_to_motors`, with the thrust linearisation of
//! AP_Motors_Thrust_Linearization.cpp. Written from the behaviour, not the code.
//!
//! Inputs are the rate controllers' roll/pitch/yaw demands (±1) and the throttle (0..1); outputs
//! are per-motor thrust fractions and PWM. The factor table is set at frame setup (normalised,
//! `init_frame`) or replaced at run time exactly as `Motors_dynamic:load_factors` does
//! (`load_factors`: copied as given, no normalisation; AP_MotorsMatrix_Scripting_Dynamic.cpp).

use crate::model::output_chain::VoltageScale;
use crate::model::{FactorTable, OutputChain, MAX_MOTORS};

/// Which axes the mixer could not deliver in the last call (AP_Motors `limit`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MixerLimits {
    pub roll: bool,
    pub pitch: bool,
    pub yaw: bool,
    pub throttle_lower: bool,
    pub throttle_upper: bool,
}

/// The demands for one mixer call.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MixerInput {
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
    /// Throttle after the motors' throttle filter, 0..1 thrust.
    pub throttle: f64,
    /// `_throttle_avg_max` from the attitude controller's throttle/RPY mix.
    pub throttle_avg_max: f64,
}

#[derive(Clone, Debug)]
pub struct Mixer {
    factors: FactorTable,
    chain: OutputChain,
    /// MOT_YAW_HEADROOM.
    yaw_headroom: f64,
    /// Per-motor thrust outputs `_thrust_rpyt_out`, 0..1 (may exceed 1 for a lost motor).
    thrust_out: [f64; MAX_MOTORS],
    thrust_out_filt: [f64; MAX_MOTORS],
    actuator: [f64; MAX_MOTORS],
    pub limits: MixerLimits,
    thrust_boost: bool,
    thrust_boost_ratio: f64,
    thrust_balanced: bool,
    motor_lost_index: usize,
    throttle_out: f64,
    voltage: VoltageScale,
    dt_s: f64,
}

impl Mixer {
    /// A mixer for `chain`'s vehicle, running every `dt_s` seconds, with `factors` set as at
    /// frame setup (normalised like AP_MotorsMatrix::normalise_rpy_factors).
    pub fn new(factors: FactorTable, chain: OutputChain, dt_s: f64) -> Mixer {
        let mut t = factors;
        crate::model::normalise_rpy_factors(&mut t);
        Mixer {
            factors: t,
            chain,
            yaw_headroom: chain.yaw_headroom,
            thrust_out: [0.0; MAX_MOTORS],
            thrust_out_filt: [0.0; MAX_MOTORS],
            actuator: [0.0; MAX_MOTORS],
            limits: MixerLimits::default(),
            thrust_boost: false,
            thrust_boost_ratio: 0.0,
            thrust_balanced: true,
            motor_lost_index: 0,
            throttle_out: 0.0,
            voltage: VoltageScale::NONE,
            dt_s,
        }
    }

    /// `Motors_dynamic:load_factors`: replaces the table as given. Returns false (and keeps the
    /// old table) when the motor count differs or a value is not finite, as the binding refuses
    /// a table it cannot use.
    pub fn load_factors(&mut self, table: FactorTable) -> bool {
        if table.len() != self.factors.len() || !table.is_finite() {
            return false;
        }
        self.factors = table;
        true
    }

    pub fn factors(&self) -> &FactorTable {
        &self.factors
    }

    pub fn motor_count(&self) -> usize {
        self.factors.len()
    }

    /// Battery compensation from a resting voltage (MOT_BAT_VOLT_MAX/MIN).
    pub fn set_battery_voltage(&mut self, resting_v: f64) {
        self.voltage = self.chain.voltage_scale(resting_v);
    }

    /// 1 / lift_max: the gain ArduPilot applies to all inputs.
    pub fn compensation_gain(&self) -> f64 {
        1.0 / self.voltage.lift_max
    }

    pub fn thrust_boost(&self) -> bool {
        self.thrust_boost
    }

    /// ArduCopter's thrust-loss check turns this on (see `ThrustLossCheck`).
    pub fn set_thrust_boost(&mut self, on: bool) {
        self.thrust_boost = on;
    }

    pub fn thrust_balanced(&self) -> bool {
        self.thrust_balanced
    }

    /// Index (0-based) of the motor the failed-motor check suspects.
    pub fn motor_lost_index(&self) -> usize {
        self.motor_lost_index
    }

    /// The throttle the mixer actually delivered (`_throttle_out`).
    pub fn throttle_out(&self) -> f64 {
        self.throttle_out
    }

    /// Per-motor thrust fractions of the last call.
    pub fn thrust_out(&self) -> &[f64] {
        &self.thrust_out[..self.factors.len()]
    }

    fn boost_ratio(&self, boost: f64, normal: f64) -> f64 {
        self.thrust_boost_ratio * boost + (1.0 - self.thrust_boost_ratio) * normal
    }

    /// One mixer call: `output_armed_stabilizing` then `check_for_failed_motor`, then the
    /// thrust→actuator→PWM chain into `pwm_us`. `spool_up_time_s` (MOT_SPOOL_TIME) paces the
    /// thrust-boost ratio as AP_MotorsMulticopter::output_logic does.
    // Index loops mirror AP_MotorsMatrix: several per-motor arrays are read and written at once.
    #[allow(clippy::needless_range_loop)]
    pub fn output(&mut self, input: &MixerInput, spool_up_time_s: f64, pwm_us: &mut [f64]) {
        let n = self.factors.len();
        let table = self.factors;
        let rows = table.rows();
        let step = self.dt_s / spool_up_time_s.max(self.dt_s);
        self.thrust_boost_ratio = if self.thrust_boost {
            (self.thrust_boost_ratio + step).min(1.0)
        } else {
            (self.thrust_boost_ratio - step).max(0.0)
        };
        self.limits = MixerLimits::default();
        let g = self.compensation_gain();
        // A non-finite demand is dropped rather than mixed: it must never reach a PWM output.
        let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
        let roll = finite(input.roll) * g;
        let pitch = finite(input.pitch) * g;
        let mut yaw = finite(input.yaw) * g;
        let mut throttle = input.throttle * g;
        let mut throttle_avg_max = finite(input.throttle_avg_max) * g;
        let throttle_max = self.boost_ratio(1.0, g);
        if throttle <= 0.0 || throttle.is_nan() {
            throttle = 0.0;
            self.limits.throttle_lower = true;
        }
        if throttle >= throttle_max {
            throttle = throttle_max;
            self.limits.throttle_upper = true;
        }
        throttle_avg_max = throttle_avg_max.clamp(throttle, throttle_max.max(throttle));
        // The throttle that leaves the most room for roll, pitch and yaw.
        let mut throttle_best_rpy = throttle_avg_max.min(0.5);
        let lost = self.motor_lost_index;
        let boost = self.thrust_boost;

        // Yaw room: how much yaw fits above/below each motor's roll+pitch share.
        let mut yaw_allowed: f64 = 1.0;
        for i in 0..n {
            let f = rows[i];
            self.thrust_out[i] = roll * f.roll as f64 + pitch * f.pitch as f64;
            let yf = f.yaw as f64;
            if yf != 0.0 && (!boost || i != lost) {
                let at_best = throttle_best_rpy + self.thrust_out[i];
                let room = if yaw * yf > 0.0 {
                    1.0 - at_best
                } else {
                    at_best
                };
                yaw_allowed = yaw_allowed.min(room.max(0.0) / yf.abs());
            }
        }
        // MOT_YAW_HEADROOM guarantees yaw some room; thrust boost raises it to 0.5.
        let yaw_allowed_min = self.boost_ratio(0.5, self.yaw_headroom * 0.001);
        yaw_allowed = yaw_allowed.max(yaw_allowed_min);
        if boost {
            let yf = rows[lost].yaw as f64;
            if yf != 0.0 {
                let at_best = throttle_best_rpy + self.thrust_out[lost];
                let room = if yaw * yf > 0.0 {
                    1.0 - at_best
                } else {
                    at_best
                };
                let m = room.max(0.0) / yf.abs();
                yaw_allowed = self.boost_ratio(yaw_allowed, yaw_allowed.min(m));
            }
        }
        if yaw.abs() > yaw_allowed {
            yaw = yaw.clamp(-yaw_allowed, yaw_allowed);
            self.limits.yaw = true;
        }

        let mut rpy_low: f64 = 1.0;
        let mut rpy_high: f64 = -1.0;
        for i in 0..n {
            self.thrust_out[i] += yaw * rows[i].yaw as f64;
            rpy_low = rpy_low.min(self.thrust_out[i]);
            if self.thrust_out[i] > rpy_high && (!boost || i != lost) {
                rpy_high = self.thrust_out[i];
            }
        }
        if boost && self.thrust_out[lost] > rpy_high {
            rpy_high = self.boost_ratio(rpy_high, self.thrust_out[lost]);
        }

        // Scale roll/pitch/yaw down when they do not fit in the output range.
        let mut rpy_scale: f64 = 1.0;
        if rpy_high - rpy_low > 1.0 {
            rpy_scale = 1.0 / (rpy_high - rpy_low);
        }
        if throttle_avg_max + rpy_low < 0.0 {
            rpy_scale = rpy_scale.min(-throttle_avg_max / rpy_low);
        }
        rpy_high *= rpy_scale;
        rpy_low *= rpy_scale;
        throttle_best_rpy = -rpy_low;
        let mut thr_adj = throttle - throttle_best_rpy;
        if rpy_scale < 1.0 {
            self.limits.roll = true;
            self.limits.pitch = true;
            self.limits.yaw = true;
            if thr_adj > 0.0 {
                self.limits.throttle_upper = true;
            }
            thr_adj = 0.0;
        } else if thr_adj < 0.0 {
            thr_adj = 0.0;
        } else if thr_adj > 1.0 - (throttle_best_rpy + rpy_high) {
            thr_adj = 1.0 - (throttle_best_rpy + rpy_high);
            self.limits.throttle_upper = true;
        }
        let thr_plus_adj = throttle_best_rpy + thr_adj;
        for i in 0..n {
            self.thrust_out[i] =
                thr_plus_adj * rows[i].throttle as f64 + rpy_scale * self.thrust_out[i];
        }
        self.throttle_out = thr_plus_adj / g;
        self.check_for_failed_motor(thr_plus_adj);

        // output_to_motors (THROTTLE_UNLIMITED): thrust → actuator → PWM.
        for i in 0..n {
            let t = self.thrust_out[i].clamp(0.0, 1.0);
            let r = self.chain.apply_thrust_curve(t, self.voltage);
            self.actuator[i] =
                self.chain.spin_min + (self.chain.spin_max - self.chain.spin_min) * r;
            if i < pwm_us.len() {
                pwm_us[i] = self.chain.actuator_to_pwm(self.actuator[i]);
            }
        }
    }

    /// AP_MotorsMatrix::check_for_failed_motor: a 0.5 s filtered look for one motor doing far
    /// more than its share; only frames with 6 or more motors are judged.
    fn check_for_failed_motor(&mut self, thr_plus_adj: f64) {
        let n = self.factors.len();
        let alpha = self.dt_s / (self.dt_s + 0.5);
        let mut high = 0.0;
        let mut sum = 0.0;
        for i in 0..n {
            self.thrust_out_filt[i] += alpha * (self.thrust_out[i] - self.thrust_out_filt[i]);
            sum += self.thrust_out_filt[i];
            if self.thrust_out_filt[i] > high {
                high = self.thrust_out_filt[i];
                if !self.thrust_boost {
                    self.motor_lost_index = i;
                }
            }
        }
        let balance = if sum > 0.1 {
            high * n as f64 / sum
        } else {
            1.0
        };
        if n >= 6 && balance >= 1.5 && self.thrust_balanced {
            self.thrust_balanced = false;
        }
        if balance <= 1.25 && !self.thrust_balanced {
            self.thrust_balanced = true;
        }
        // Boost ends once throttle fits again, no motor is near full and thrust is balanced.
        if self.compensation_gain() > thr_plus_adj && high < 0.9 && self.thrust_balanced {
            self.thrust_boost = false;
        }
    }
}
