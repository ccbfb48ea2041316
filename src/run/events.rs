//! Failure identification events: a motor's η̂ (before eq. 24) crossing ζ, one way or the other,
//! confirmed once the crossing has held. The pipeline owns the detector; replay, the bridge's
//! STATUSTEXT and the demo read its events.

use crate::model::MAX_MOTORS;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum EventKind {
    Identified,
    Cleared,
}

/// A motor's effectiveness estimate crossing ζ (eq. 24's "healthy" threshold) one way or the other.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct IdentificationEvent {
    /// ArduPilot motor number, 1-based.
    pub motor: usize,
    pub kind: EventKind,
    /// When the crossing began: the earliest the estimate showed it.
    pub time_boot_ms: u64,
    /// When it was confirmed (held for `confirm_ms`): the moment the bridge acts on it and
    /// reports it, so the time-to-identification a flight sees.
    pub confirmed_ms: u64,
    /// The optimiser's η̂ (before eq. 24 shaping) at that moment.
    pub effectiveness: f64,
}

/// Tracks which motors are below ζ and turns crossings into events. A crossing counts once
/// it has held for `confirm_ms`: a motor coming back to life shakes its neighbours' estimates
/// for a few updates, and an operator must not be told of a failure that lasted 10 ms.
#[derive(Clone, Debug)]
pub struct EventDetector {
    zeta: f64,
    confirm_ms: u64,
    /// Within `settle_ms` of another motor's identification, a new one needs η̂ below this.
    second_threshold: f64,
    settle_ms: u64,
    last_identified_ms: Option<u64>,
    degraded: [bool; MAX_MOTORS],
    /// Since when the estimate has been on the other side of ζ, if it has.
    crossing_since_ms: [Option<u64>; MAX_MOTORS],
}

/// How long a crossing of ζ must hold before it is an event.
pub const DEFAULT_CONFIRM_MS: u64 = 50;

/// How long after an identification a further one needs stronger evidence.
pub const DEFAULT_SETTLE_MS: u64 = 1000;

/// That evidence: η̂ below this fraction of ξ. The deepest transient dips of healthy rotors in
/// the Monte-Carlo campaign were 0.39 and 0.40 (ξ = 0.45); a second complete failure reads ~0.
pub const SECOND_FAILURE_XI_FRACTION: f64 = 0.5;

impl EventDetector {
    pub fn new(zeta: f64, confirm_ms: u64) -> Self {
        EventDetector {
            zeta,
            confirm_ms,
            second_threshold: zeta,
            settle_ms: 0,
            last_identified_ms: None,
            degraded: [false; MAX_MOTORS],
            crossing_since_ms: [None; MAX_MOTORS],
        }
    }

    /// For `settle_ms` after a motor is identified, another one is identified only below
    /// `threshold` (below ξ, eq. 24's "failed" level) instead of ζ. Why: a rotor's failure
    /// transient shakes the estimates of the rotors that share its thrust and yaw columns (the
    /// opposite rotor of the same spin on its diagonal): in the Monte-Carlo campaign motor 3
    /// failing at 3 m/s put motor 6 at 0.39 for ~100 ms, motor 4 at 10 m/s motor 5 at 0.40 for
    /// ~120 ms. A second complete failure falls to ~0 anyway; a second partial one is reported
    /// once the first has settled. The allocation is not gated: it follows η̂ throughout.
    pub fn with_second_failure_threshold(mut self, threshold: f64, settle_ms: u64) -> Self {
        self.second_threshold = threshold.min(self.zeta);
        self.settle_ms = settle_ms;
        self
    }

    /// Drops every crossing not yet confirmed: the estimate in between could not be acted on
    /// (it was ambiguous), so the time it spent there does not count towards `confirm_ms`.
    pub fn forget_pending(&mut self) {
        self.crossing_since_ms = [None; MAX_MOTORS];
    }

    pub fn is_degraded(&self, motor_index: usize) -> bool {
        self.degraded.get(motor_index).copied().unwrap_or(false)
    }

    /// Feeds one estimate; events are stamped with the time the crossing began.
    pub fn observe(
        &mut self,
        time_boot_ms: u64,
        eta_raw: &[f64],
        out: &mut Vec<IdentificationEvent>,
    ) {
        let settling = self
            .last_identified_ms
            .is_some_and(|t| time_boot_ms < t + self.settle_ms);
        for (i, &e) in eta_raw.iter().enumerate().take(MAX_MOTORS) {
            let threshold = if settling && !self.degraded[i] {
                self.second_threshold
            } else {
                self.zeta
            };
            let below = e < threshold;
            if below == self.degraded[i] {
                self.crossing_since_ms[i] = None;
                continue;
            }
            let since = *self.crossing_since_ms[i].get_or_insert(time_boot_ms);
            if time_boot_ms >= since + self.confirm_ms {
                self.degraded[i] = below;
                self.crossing_since_ms[i] = None;
                let kind = if below {
                    self.last_identified_ms = Some(time_boot_ms);
                    EventKind::Identified
                } else {
                    EventKind::Cleared
                };
                out.push(IdentificationEvent {
                    motor: i + 1,
                    kind,
                    time_boot_ms: since,
                    confirmed_ms: time_boot_ms,
                    effectiveness: e,
                });
            }
        }
    }
}
