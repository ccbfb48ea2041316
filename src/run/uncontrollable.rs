//! What the bridge does when a failure it has identified cannot be flown: a quad-X that lost a
//! motor, or a double failure the allocation refuses (issue #17). ArduCopter's own answer, the
//! automatic parachute release of crash_check.cpp, waits for 30° of attitude error held for a
//! whole second, by which time the vehicle has fallen and tumbled.
//!
//! The action is taken once, and only when the failure is confirmed:
//! - the estimate is not ambiguous, and at least one motor has passed the pipeline's own
//!   confirmation (η̂ below ζ for `confirm_ms`, the same rule that reports it identified);
//! - the allocation solved for exactly that set of motors and refused it as uncontrollable;
//! - both have held, without a break, for `confirm_s` of vehicle time since.
//!
//! It re-arms only when every motor is healthy again. Nothing here sends anything: the bridge
//! does, and never in --shadow.

use serde::{Deserialize, Serialize};

/// `[on_uncontrollable] action` of the estimator configuration.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UncontrollableAction {
    /// Report only (the default).
    #[default]
    None,
    /// Switch the flight controller to LAND.
    Land,
    /// MAV_CMD_DO_PARACHUTE with PARACHUTE_RELEASE (ArduPilot's AP_Parachute, CHUTE_ENABLED 1).
    Parachute,
}

impl UncontrollableAction {
    pub fn name(self) -> &'static str {
        match self {
            UncontrollableAction::None => "none",
            UncontrollableAction::Land => "land",
            UncontrollableAction::Parachute => "parachute",
        }
    }
}

/// One uncontrollable failure, confirmed: what to do and which motors it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Uncontrollable {
    pub action: UncontrollableAction,
    /// Bit i = motor i+1.
    pub motors: u16,
    pub time_us: u64,
}

impl Uncontrollable {
    /// The motors, numbered from 1.
    pub fn motor_numbers(&self) -> Vec<usize> {
        (0..16)
            .filter(|i| self.motors & (1 << i) != 0)
            .map(|i| i + 1)
            .collect()
    }
}

/// An uncontrollable call as `nfft replay --json` reports it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct UncontrollableCall {
    pub time_boot_ms: u64,
    pub motors: Vec<usize>,
    /// What the bridge would have done: "none", "land" or "parachute".
    pub action: &'static str,
}

impl From<&Uncontrollable> for UncontrollableCall {
    fn from(u: &Uncontrollable) -> Self {
        UncontrollableCall {
            time_boot_ms: u.time_us / 1000,
            motors: u.motor_numbers(),
            action: u.action.name(),
        }
    }
}

/// Confirms an uncontrollable failure from the pipeline's state, estimate by estimate.
#[derive(Clone, Debug)]
pub struct UncontrollableWatch {
    action: UncontrollableAction,
    confirm_us: u64,
    since_us: Option<u64>,
    taken: bool,
}

impl UncontrollableWatch {
    pub fn new(action: UncontrollableAction, confirm_s: f64) -> Self {
        UncontrollableWatch {
            action,
            confirm_us: (confirm_s.max(0.0) * 1e6).round() as u64,
            since_us: None,
            taken: false,
        }
    }

    /// One estimate. `confirmed`: the motors past the pipeline's confirmation (bit i = motor
    /// i+1); `refused`: the motors the last solve was for, when it refused them as
    /// uncontrollable. Returns the failure once, when it is due.
    pub fn step(
        &mut self,
        time_us: u64,
        ambiguous: bool,
        confirmed: u16,
        refused: Option<u16>,
    ) -> Option<Uncontrollable> {
        if confirmed == 0 {
            self.taken = false;
            self.since_us = None;
            return None;
        }
        if ambiguous || refused != Some(confirmed) {
            self.since_us = None;
            return None;
        }
        let since = *self.since_us.get_or_insert(time_us);
        if self.taken || time_us < since + self.confirm_us {
            return None;
        }
        self.taken = true;
        Some(Uncontrollable {
            action: self.action,
            motors: confirmed,
            time_us,
        })
    }

    pub fn taken(&self) -> bool {
        self.taken
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const M1: u16 = 1;

    fn watch() -> UncontrollableWatch {
        UncontrollableWatch::new(UncontrollableAction::Parachute, 0.05)
    }

    #[test]
    fn fires_once_after_the_confirmation_and_rearms_only_when_healthy() {
        let mut w = watch();
        assert_eq!(w.step(1_000_000, false, M1, Some(M1)), None);
        assert_eq!(w.step(1_040_000, false, M1, Some(M1)), None);
        let due = w
            .step(1_050_000, false, M1, Some(M1))
            .expect("due at 50 ms");
        assert_eq!((due.motors, due.time_us), (M1, 1_050_000));
        assert_eq!(w.step(1_100_000, false, M1, Some(M1)), None, "once");
        assert_eq!(w.step(2_000_000, false, 0, None), None);
        assert!(!w.taken());
        assert_eq!(w.step(3_000_000, false, M1, Some(M1)), None);
        assert!(w.step(3_050_000, false, M1, Some(M1)).is_some(), "re-armed");
    }

    #[test]
    fn an_ambiguous_estimate_or_another_refused_set_breaks_the_confirmation() {
        let mut w = watch();
        assert_eq!(w.step(0, false, M1, Some(M1)), None);
        assert_eq!(w.step(40_000, true, M1, Some(M1)), None);
        assert_eq!(
            w.step(60_000, false, M1, Some(M1)),
            None,
            "restarted at 60 ms"
        );
        assert_eq!(w.step(100_000, false, M1, Some(M1 | 2)), None);
        assert_eq!(
            w.step(120_000, false, M1, Some(M1)),
            None,
            "restarted at 120 ms"
        );
        assert_eq!(w.step(150_000, false, M1, None), None, "flown after all");
        assert_eq!(w.step(200_000, false, M1, Some(M1)), None);
        assert!(w.step(250_000, false, M1, Some(M1)).is_some());
    }
}
