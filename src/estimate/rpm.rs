//! ESC rpm as a thrust measurement: the ceiling it puts on η̂ (docs/estimator.md, "rpm as a
//! measurement").
//!
//! A rotor's rpm bounds its thrust from above, never from below: a motor that spins slowly cannot
//! make its commanded thrust, but a damaged propeller spins at full speed with its thrust gone.
//! So rpm enters eq. 23 as an upper bound of the box, η_i ≤ κ_i + margin, where
//!   κ_i = T(rpm_i) / u_i
//! is the thrust fraction the rotor's speed can make, over the thrust fraction commanded. T is the
//! vehicle file's law (`[esc_rpm]`): s = rpm / rpm_at_full, then
//!   thrust_squared     T = s²                 (a real propeller: thrust ∝ rpm²)
//!   linear_in_command  T = (1 − e)·s + e·s²   (ArduPilot SITL: rpm ∝ command, SIM_Frame.cpp;
//!                                              e the rotor's prop_expo, SIM_Motor.cpp)
//! A normal rpm gives κ ≈ 1, a ceiling above 1, and no constraint at all.

use super::config::RpmConfig;
use crate::model::{RpmLaw, Vehicle, MAX_MOTORS};

/// The vehicle's side of the rpm measurement (from its `[esc_rpm]` table and rotors).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EscRpmParams {
    pub law: RpmLaw,
    /// rpm at full command; 0: calibrated online from healthy flight.
    pub rpm_at_full: f64,
    /// Each rotor's physical thrust curve exponent (the linear law's e).
    pub prop_expo: [f64; MAX_MOTORS],
}

impl Default for EscRpmParams {
    fn default() -> Self {
        EscRpmParams {
            law: RpmLaw::ThrustSquared,
            rpm_at_full: 0.0,
            prop_expo: [0.0; MAX_MOTORS],
        }
    }
}

impl EscRpmParams {
    pub fn from_vehicle(vehicle: &Vehicle) -> Self {
        let mut prop_expo = [0.0; MAX_MOTORS];
        for (e, r) in prop_expo.iter_mut().zip(vehicle.rotors()) {
            *e = r.prop_expo;
        }
        EscRpmParams {
            law: vehicle.esc_rpm.law,
            rpm_at_full: vehicle.esc_rpm.rpm_at_full,
            prop_expo,
        }
    }

    /// Thrust fraction of rotor `i` spinning at `s` = rpm / rpm_at_full.
    pub fn thrust_at(&self, i: usize, s: f64) -> f64 {
        let s = s.max(0.0);
        match self.law {
            RpmLaw::ThrustSquared => s * s,
            RpmLaw::LinearInCommand => {
                let e = self.prop_expo[i];
                (1.0 - e) * s + e * s * s
            }
        }
    }

    /// The inverse: the speed s a healthy rotor `i` has at thrust fraction `u`.
    pub fn speed_for(&self, i: usize, u: f64) -> f64 {
        let u = u.max(0.0);
        match self.law {
            RpmLaw::ThrustSquared => u.sqrt(),
            RpmLaw::LinearInCommand => {
                let e = self.prop_expo[i];
                if e.abs() < 1e-9 {
                    u
                } else {
                    ((e - 1.0) + ((1.0 - e) * (1.0 - e) + 4.0 * e * u).sqrt()) / (2.0 * e)
                }
            }
        }
    }
}

/// What rpm says at one update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RpmCeiling {
    /// κ_i: the fraction of its commanded thrust rotor i can be making at its rpm; NaN where
    /// rpm says nothing (no sample, a silent ESC, a command too low, no calibration yet).
    pub kept: [f64; MAX_MOTORS],
    /// η̂_i ≤ eta_max_i: κ_i + margin, +∞ where rpm says nothing.
    pub eta_max: [f64; MAX_MOTORS],
}

impl RpmCeiling {
    pub fn none() -> Self {
        RpmCeiling {
            kept: [f64::NAN; MAX_MOTORS],
            eta_max: [f64::INFINITY; MAX_MOTORS],
        }
    }
}

/// Turns ESC rpm into ceilings on η̂. Owns the expected-rpm scale and its calibration.
pub struct RpmModel {
    cfg: RpmConfig,
    esc: EscRpmParams,
    m: usize,
    /// rpm at full command: the vehicle file's, or calibrated (0 until the first calibration).
    rpm_at_full: f64,
    /// The command each rotor's rpm is compared with: follows a falling command at once and a
    /// rising one with `command_rise_s`, so that telemetry a period old, taken while the command
    /// rose, reads as more thrust than it is and never as less (a healthy motor is never held down).
    u_ref: [f64; MAX_MOTORS],
}

impl RpmModel {
    pub fn new(cfg: RpmConfig, esc: EscRpmParams, m: usize) -> Self {
        RpmModel {
            rpm_at_full: esc.rpm_at_full,
            cfg,
            esc,
            m: m.min(MAX_MOTORS),
            u_ref: [f64::NAN; MAX_MOTORS],
        }
    }

    /// The rpm scale in use (0: not calibrated yet).
    pub fn rpm_at_full(&self) -> f64 {
        self.rpm_at_full
    }

    /// The ceilings for `rpm` (NaN: that ESC is silent) against the thrust commands, lagged
    /// by the rotors' time constant and as sent.
    /// `suspected`: the estimate doubts some motor, so the online calibration holds still;
    /// a calibration that learnt during a failure would learn the failure.
    /// `None` with rpm turned off.
    pub fn ceiling(
        &mut self,
        dt_s: f64,
        rpm: &[f64; MAX_MOTORS],
        u_lagged: &[f64; MAX_MOTORS],
        u_command: &[f64; MAX_MOTORS],
        suspected: bool,
    ) -> Option<RpmCeiling> {
        if !self.cfg.enabled {
            return None;
        }
        let rise = 1.0 - (-dt_s.max(0.0) / self.cfg.command_rise_s).exp();
        for i in 0..self.m {
            // A rotor may slow down with a falling command faster than the lag model says
            // (closed loop, 3 + 8 at 25 % at 7.5 m/s: motor 7 cycled between 0 and 0.6, its rpm
            // read 0.67 of the lagged command just after each drop, and at a margin of 0.03 it
            // was named). So the expected speed is the lower of the two, never above the command.
            let u = u_lagged[i].min(u_command[i]);
            if !u.is_finite() {
                continue;
            }
            let r = &mut self.u_ref[i];
            *r = if !r.is_finite() || u < *r {
                u
            } else {
                *r + rise * (u - *r)
            };
        }
        let mut out = RpmCeiling::none();
        let min_u = self.cfg.min_thrust_fraction;
        let usable = move |i: usize, u_ref: &[f64; MAX_MOTORS]| {
            rpm[i].is_finite() && rpm[i] >= 0.0 && u_ref[i] >= min_u
        };
        if self.esc.rpm_at_full == 0.0 && !suspected {
            self.calibrate(dt_s, rpm, &usable);
        }
        let k = self.rpm_at_full;
        if !(k.is_finite() && k > 0.0) {
            return Some(out);
        }
        for i in 0..self.m {
            if !usable(i, &self.u_ref) {
                continue;
            }
            let kept = self.esc.thrust_at(i, rpm[i] / k) / self.u_ref[i];
            if kept.is_finite() {
                out.kept[i] = kept;
                out.eta_max[i] = kept + self.cfg.margin;
            }
        }
        Some(out)
    }

    /// One step of the online scale: the median over the rotors of rpm / (expected speed), so
    /// that a minority of failing rotors cannot move it.
    fn calibrate(
        &mut self,
        dt_s: f64,
        rpm: &[f64; MAX_MOTORS],
        usable: &dyn Fn(usize, &[f64; MAX_MOTORS]) -> bool,
    ) {
        let mut x = [0.0; MAX_MOTORS];
        let mut n = 0;
        for i in 0..self.m {
            let s = self.esc.speed_for(i, self.u_ref[i]);
            if usable(i, &self.u_ref) && rpm[i] > 0.0 && s > 0.0 {
                x[n] = rpm[i] / s;
                n += 1;
            }
        }
        // Fewer than half the rotors reporting could be a minority of healthy ones.
        if n == 0 || 2 * n <= self.m {
            return;
        }
        let x = &mut x[..n];
        x.sort_by(f64::total_cmp);
        let median = if n % 2 == 1 {
            x[n / 2]
        } else {
            0.5 * (x[n / 2 - 1] + x[n / 2])
        };
        if !(median.is_finite() && median > 0.0) {
            return;
        }
        if self.rpm_at_full > 0.0 {
            let k = 1.0 - (-dt_s.max(0.0) / self.cfg.calibration_time_s).exp();
            self.rpm_at_full += k * (median - self.rpm_at_full);
        } else {
            self.rpm_at_full = median;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn sitl() -> EscRpmParams {
        EscRpmParams {
            law: RpmLaw::LinearInCommand,
            rpm_at_full: 15_000.0,
            prop_expo: [0.65; MAX_MOTORS],
        }
    }

    #[test]
    fn the_laws_invert() {
        for esc in [sitl(), EscRpmParams::default()] {
            for k in 1..=20 {
                let u = k as f64 / 20.0;
                let back = esc.thrust_at(0, esc.speed_for(0, u));
                assert!((back - u).abs() < 1e-12, "{:?}: {u} → {back}", esc.law);
            }
        }
    }

    #[test]
    fn sitl_engine_mul_half_reads_as_the_thrust_it_leaves() {
        // SIM_ENGINE_MUL 0.5 at c = 0.55: pwm 1590 → 1295, c' = 0.181.
        let esc = sitl();
        let (c, c_failed) = (0.55, (0.5 * 590.0 + 1000.0 - 1150.0) / 800.0);
        let u = esc.thrust_at(0, c);
        let mut model = RpmModel::new(RpmConfig::default(), esc, 8);
        let mut rpm = [c * 15_000.0; MAX_MOTORS];
        rpm[3] = c_failed * 15_000.0;
        let out = model
            .ceiling(0.005, &rpm, &[u; MAX_MOTORS], &[u; MAX_MOTORS], false)
            .unwrap();
        let expected = esc.thrust_at(0, c_failed) / u;
        assert!((out.kept[3] - expected).abs() < 1e-12);
        assert!(out.kept[3] < 0.25, "{}", out.kept[3]);
        assert!((out.kept[0] - 1.0).abs() < 1e-12);
        assert!(out.eta_max[0] > 1.0);
    }

    #[test]
    fn rpm_says_nothing_when_it_cannot() {
        let mut model = RpmModel::new(RpmConfig::default(), sitl(), 8);
        let mut rpm = [8_000.0; MAX_MOTORS];
        rpm[0] = f64::NAN;
        rpm[1] = f64::INFINITY;
        let mut u = [0.4; MAX_MOTORS];
        u[2] = 0.0;
        u[3] = f64::NAN;
        let out = model.ceiling(0.005, &rpm, &u, &u, false).unwrap();
        for i in 0..4 {
            assert!(
                out.kept[i].is_nan() && out.eta_max[i].is_infinite(),
                "motor {}",
                i + 1
            );
        }
        let off = RpmConfig {
            enabled: false,
            ..RpmConfig::default()
        };
        assert!(RpmModel::new(off, sitl(), 8)
            .ceiling(0.005, &rpm, &u, &u, false)
            .is_none());
        // No scale in the file and none learnt yet: nothing, rather than a division by zero.
        let mut blind = RpmModel::new(RpmConfig::default(), EscRpmParams::default(), 8);
        let out = blind
            .ceiling(0.005, &[0.0; MAX_MOTORS], &u, &u, false)
            .unwrap();
        assert!(out.kept.iter().all(|k| k.is_nan()));
    }

    #[test]
    fn a_rotor_slowing_with_its_command_is_not_capped() {
        // The command fell from 0.6 to 0.1; the lag model still has the rotor at 0.4, but it
        // already spins as 0.1 asks. Judged on the lagged command alone it reads κ = 0.25.
        let esc = EscRpmParams {
            rpm_at_full: 6_000.0,
            ..EscRpmParams::default()
        };
        let fresh = || RpmModel::new(RpmConfig::default(), esc, 8);
        let rpm = [6_000.0 * 0.1f64.sqrt(); MAX_MOTORS];
        let (lagged, command) = ([0.4; MAX_MOTORS], [0.1; MAX_MOTORS]);
        let lag_only = fresh()
            .ceiling(0.005, &rpm, &lagged, &lagged, false)
            .unwrap();
        assert!(
            (lag_only.kept[0] - 0.25).abs() < 1e-9,
            "{}",
            lag_only.kept[0]
        );
        let out = fresh()
            .ceiling(0.005, &rpm, &lagged, &command, false)
            .unwrap();
        assert!((out.kept[0] - 1.0).abs() < 1e-9, "{}", out.kept[0]);
        assert!(out.eta_max[0] > 1.0);
    }

    #[test]
    fn the_calibration_holds_still_while_a_motor_is_suspected() {
        let esc = EscRpmParams::default();
        let mut model = RpmModel::new(RpmConfig::default(), esc, 8);
        let u = [0.4; MAX_MOTORS];
        let healthy = [6_000.0 * 0.4f64.sqrt(); MAX_MOTORS];
        for _ in 0..100 {
            model.ceiling(0.005, &healthy, &u, &u, false);
        }
        assert!((model.rpm_at_full() - 6_000.0).abs() < 1e-6);
        // Three of eight rotors slow down: the median does not follow, and while the estimate
        // suspects a motor nothing moves at all.
        let mut failing = healthy;
        for r in failing.iter_mut().take(3) {
            *r *= 0.5;
        }
        for _ in 0..2000 {
            model.ceiling(0.005, &failing, &u, &u, false);
        }
        assert!((model.rpm_at_full() - 6_000.0).abs() < 1e-6);
        let all_slow = [3_000.0; MAX_MOTORS];
        for _ in 0..2000 {
            model.ceiling(0.005, &all_slow, &u, &u, true);
        }
        assert!((model.rpm_at_full() - 6_000.0).abs() < 1e-6);
        let out = model.ceiling(0.005, &failing, &u, &u, true).unwrap();
        assert!((out.kept[0] - 0.25).abs() < 1e-9 && (out.kept[5] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn the_vehicle_file_declares_the_law_and_its_errors_name_the_line() {
        let path = std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/params/sitl-octa.toml"
        ));
        let text = std::fs::read_to_string(path).unwrap();
        let v = Vehicle::from_toml_str(&text, path).unwrap();
        let esc = EscRpmParams::from_vehicle(&v);
        assert_eq!(esc.law, RpmLaw::LinearInCommand);
        assert_eq!((esc.rpm_at_full, esc.prop_expo[7]), (15_000.0, 0.65));
        let bad = text.replace("rpm_at_full = 15000.0", "rpm_at_full = -1.0");
        let line = bad.lines().position(|l| l.contains("-1.0")).unwrap() + 1;
        let err = Vehicle::from_toml_str(&bad, Path::new("v.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(&format!("v.toml:{line}")) && err.contains("rpm_at_full"),
            "{err}"
        );
        let bad = text.replace("\"linear_in_command\"", "\"cubic\"");
        let err = Vehicle::from_toml_str(&bad, Path::new("v.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("v.toml:") && err.contains("cubic"), "{err}");
    }

    #[test]
    fn a_rising_command_does_not_hold_a_healthy_motor_down() {
        let mut model = RpmModel::new(RpmConfig::default(), sitl(), 8);
        let esc = sitl();
        let mut u = [esc.thrust_at(0, 0.5); MAX_MOTORS];
        let rpm = [0.5 * 15_000.0; MAX_MOTORS];
        model.ceiling(0.005, &rpm, &u, &u, false);
        // The command steps up; the rpm sample is the old one.
        u[0] = esc.thrust_at(0, 0.7);
        let out = model.ceiling(0.005, &rpm, &u, &u, false).unwrap();
        assert!(out.eta_max[0] > 0.9, "{}", out.eta_max[0]);
    }
}
