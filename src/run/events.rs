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
    pub time_boot_ms: u64,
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
    degraded: [bool; MAX_MOTORS],
    /// Since when the estimate has been on the other side of ζ, if it has.
    crossing_since_ms: [Option<u64>; MAX_MOTORS],
}

/// How long a crossing of ζ must hold before it is an event.
pub const DEFAULT_CONFIRM_MS: u64 = 50;

impl EventDetector {
    pub fn new(zeta: f64, confirm_ms: u64) -> Self {
        EventDetector {
            zeta,
            confirm_ms,
            degraded: [false; MAX_MOTORS],
            crossing_since_ms: [None; MAX_MOTORS],
        }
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
        for (i, &e) in eta_raw.iter().enumerate().take(MAX_MOTORS) {
            let below = e < self.zeta;
            if below == self.degraded[i] {
                self.crossing_since_ms[i] = None;
                continue;
            }
            let since = *self.crossing_since_ms[i].get_or_insert(time_boot_ms);
            if time_boot_ms >= since + self.confirm_ms {
                self.degraded[i] = below;
                self.crossing_since_ms[i] = None;
                let kind = if below {
                    EventKind::Identified
                } else {
                    EventKind::Cleared
                };
                out.push(IdentificationEvent {
                    motor: i + 1,
                    kind,
                    time_boot_ms: since,
                    effectiveness: e,
                });
            }
        }
    }
}
