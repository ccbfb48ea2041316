//! One line per failure the replay found: `nfft replay --json`'s `failures`.
//!
//! A failure is a motor's identification up to its clear. When the same motor is identified
//! again within [`REIDENTIFIED_WITHIN_MS`] of a clear, the clear came while the motor was still
//! failing: the two spans are one failure, flagged `cleared_while_failing`.

use super::EstimateRow;
use crate::run::events::{EventKind, IdentificationEvent};

/// A clear followed this soon by the same motor's identification did not end the failure.
pub const REIDENTIFIED_WITHIN_MS: u64 = 2000;

/// The settled estimate is read from this long after the identification, ms: the first second
/// is the failure's transient and the estimator's convergence.
pub const SETTLE_AFTER_MS: u64 = 1000;

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FailureSummary {
    /// ArduPilot motor number, 1-based.
    pub motor: usize,
    /// When the estimate first crossed ζ (the identification event's `time_boot_ms`).
    pub onset_ms: u64,
    /// When the identification was confirmed and acted on.
    pub identified_ms: u64,
    /// The last clear, if the log has one.
    pub cleared_ms: Option<u64>,
    /// Median raw η̂ from `SETTLE_AFTER_MS` after the identification to the clear (or the
    /// log's end); `None` when that window holds no estimate.
    pub settled_eta: Option<f64>,
    /// The motor was reported healthy and identified again within `REIDENTIFIED_WITHIN_MS`.
    pub cleared_while_failing: bool,
}

/// The failures in `events` (oldest first), with their settled η̂ from `history`.
pub fn failures(events: &[IdentificationEvent], history: &[EstimateRow]) -> Vec<FailureSummary> {
    let mut out: Vec<FailureSummary> = Vec::new();
    // Index into `out` of each motor's open failure, and of its last closed one.
    let mut open: Vec<Option<usize>> = Vec::new();
    let mut last: Vec<Option<usize>> = Vec::new();
    for e in events {
        let i = e.motor.saturating_sub(1);
        if open.len() <= i {
            open.resize(i + 1, None);
            last.resize(i + 1, None);
        }
        match e.kind {
            EventKind::Identified => {
                if open[i].is_some() {
                    continue;
                }
                let resumed = last[i].filter(|&k| {
                    out[k]
                        .cleared_ms
                        .is_some_and(|c| e.time_boot_ms <= c + REIDENTIFIED_WITHIN_MS)
                });
                open[i] = Some(match resumed {
                    Some(k) => {
                        out[k].cleared_while_failing = true;
                        out[k].cleared_ms = None;
                        k
                    }
                    None => {
                        out.push(FailureSummary {
                            motor: e.motor,
                            onset_ms: e.time_boot_ms,
                            identified_ms: e.confirmed_ms,
                            cleared_ms: None,
                            settled_eta: None,
                            cleared_while_failing: false,
                        });
                        out.len() - 1
                    }
                });
            }
            EventKind::Cleared => {
                if let Some(k) = open[i].take() {
                    out[k].cleared_ms = Some(e.time_boot_ms);
                    last[i] = Some(k);
                }
            }
        }
    }
    for f in &mut out {
        let from = f.identified_ms + SETTLE_AFTER_MS;
        let to = f.cleared_ms.unwrap_or(u64::MAX);
        let mut eta: Vec<f64> = history
            .iter()
            .filter(|r| r.armed && r.time_boot_ms >= from && r.time_boot_ms < to)
            .filter_map(|r| r.eta_raw.get(f.motor - 1).copied())
            .filter(|v| v.is_finite())
            .collect();
        f.settled_eta = median(&mut eta);
    }
    out
}

/// A stretch of flight in which the estimate was ambiguous: the mixer stayed as it was.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AmbiguitySummary {
    pub from_ms: u64,
    /// The last ambiguous estimate.
    pub to_ms: u64,
    /// Every motor the estimate named as a candidate at some point of it (1-based): the
    /// suspects and the other explanation's motors, the sets the data could not tell apart.
    pub candidates: Vec<usize>,
}

/// The ambiguous stretches of `history` (armed rows only).
pub fn ambiguities(history: &[EstimateRow], motor_count: usize) -> Vec<AmbiguitySummary> {
    let mut out: Vec<AmbiguitySummary> = Vec::new();
    let mut open = false;
    let mut mask = 0u32;
    for r in history.iter().filter(|r| r.armed) {
        if !r.ambiguous {
            open = false;
            continue;
        }
        if !open {
            out.push(AmbiguitySummary {
                from_ms: r.time_boot_ms,
                to_ms: r.time_boot_ms,
                candidates: Vec::new(),
            });
            mask = 0;
            open = true;
        }
        mask |= u32::from(r.candidates);
        if let Some(a) = out.last_mut() {
            a.to_ms = r.time_boot_ms;
            a.candidates = (0..motor_count)
                .filter(|i| mask & (1 << i) != 0)
                .map(|i| i + 1)
                .collect();
        }
    }
    out
}

/// A stretch of flight in which the detection stage was in alarm.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct AlarmSummary {
    pub from_ms: u64,
    /// The last estimate in alarm.
    pub to_ms: u64,
}

/// The alarms of `history` (armed rows only).
pub fn alarms(history: &[EstimateRow]) -> Vec<AlarmSummary> {
    let mut out: Vec<AlarmSummary> = Vec::new();
    let mut open = false;
    for r in history.iter().filter(|r| r.armed) {
        match (r.alarm, open, out.last_mut()) {
            (true, true, Some(a)) => a.to_ms = r.time_boot_ms,
            (true, _, _) => out.push(AlarmSummary {
                from_ms: r.time_boot_ms,
                to_ms: r.time_boot_ms,
            }),
            (false, _, _) => {}
        }
        open = r.alarm;
    }
    out
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::MAX_MOTORS;

    fn ev(motor: usize, kind: EventKind, t: u64) -> IdentificationEvent {
        IdentificationEvent {
            motor,
            kind,
            time_boot_ms: t,
            confirmed_ms: t + 50,
            effectiveness: 0.0,
        }
    }

    fn row(t: u64, eta3: f64) -> EstimateRow {
        let mut eta_raw = [1.0; MAX_MOTORS];
        eta_raw[2] = eta3;
        EstimateRow {
            time_boot_ms: t,
            eta_raw,
            eta: eta_raw,
            residual_force_ned_n: [0.0; 3],
            armed: true,
            ambiguous: false,
            candidates: 0,
            alarm: false,
            innovation: [0.0; 3],
        }
    }

    #[test]
    fn a_clear_and_a_quick_return_are_one_failure_cleared_while_failing() {
        use EventKind::*;
        let events = [
            ev(3, Identified, 1000),
            ev(3, Cleared, 4000),
            ev(3, Identified, 5000),
            ev(3, Cleared, 9000),
            ev(5, Identified, 20_000),
        ];
        let history: Vec<_> = (0..300)
            .map(|k| row(k * 100, if k < 90 { 0.4 } else { 1.0 }))
            .collect();
        let f = failures(&events, &history);
        assert_eq!(f.len(), 2, "{f:?}");
        assert_eq!(
            (f[0].motor, f[0].onset_ms, f[0].identified_ms),
            (3, 1000, 1050)
        );
        assert_eq!(f[0].cleared_ms, Some(9000));
        assert!(f[0].cleared_while_failing);
        // 2.05 s to 9 s: η̂ 0.4 until 8.9 s.
        assert_eq!(f[0].settled_eta, Some(0.4));
        assert_eq!((f[1].motor, f[1].cleared_ms), (5, None));
        assert!(!f[1].cleared_while_failing);
        assert_eq!(f[1].settled_eta, Some(1.0));
        // A later identification than 2 s after the clear is a new failure.
        let events = [
            ev(3, Identified, 1000),
            ev(3, Cleared, 4000),
            ev(3, Identified, 6100),
        ];
        let f = failures(&events, &history);
        assert_eq!(f.len(), 2);
        assert!(!f[0].cleared_while_failing);
        assert_eq!(f[1].settled_eta, Some(1.0));
        assert!(failures(&[], &history).is_empty());
    }

    #[test]
    fn ambiguous_stretches_name_their_candidates() {
        let mut history: Vec<_> = (0..10).map(|k| row(k * 100, 1.0)).collect();
        for r in &mut history[3..6] {
            r.ambiguous = true;
            r.candidates = 1 << 6;
        }
        history[4].candidates |= 1 << 2;
        let a = ambiguities(&history, 8);
        assert_eq!(a.len(), 1);
        assert_eq!((a[0].from_ms, a[0].to_ms), (300, 500));
        assert_eq!(a[0].candidates, vec![3, 7]);
    }

    #[test]
    fn alarms_are_stretches_of_armed_flight() {
        let mut history: Vec<_> = (0..12).map(|k| row(k * 100, 1.0)).collect();
        for k in [2, 3, 4, 7, 9, 11] {
            history[k].alarm = true;
        }
        // A disarmed row neither counts nor splits the armed stretch around it.
        history[10].armed = false;
        let a = alarms(&history);
        let spans: Vec<_> = a.iter().map(|a| (a.from_ms, a.to_ms)).collect();
        assert_eq!(spans, vec![(200, 400), (700, 700), (900, 1100)]);
    }
}
