//! What the paper reports of its flights (§IV-B), from the recorded truth: per failure event
//! the peak roll, pitch and yaw error (Table I), the time to isolate and the time for yaw to
//! come back within 0.5° (Fig. 6); per flight the mean position error (Fig. 7).

use crate::demo::metrics::{attitude_error_deg, flight_metrics, PeakErrorDeg};

use super::flight::FlightRecord;

/// Yaw counts as recovered once its error stays within this, degrees (paper §IV-B).
pub const YAW_RECOVERED_DEG: f64 = 0.5;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EventMetrics {
    /// ArduPilot motor number.
    pub motor: usize,
    pub onset_us: u64,
    pub end_us: u64,
    pub peak_error_deg: PeakErrorDeg,
    /// Onset to the pipeline reporting the failed motor identified (confirmed), s.
    pub isolation_s: Option<f64>,
}

/// One entry per failure of the flight.
pub fn event_metrics(rec: &FlightRecord) -> Vec<EventMetrics> {
    rec.failure_windows()
        .into_iter()
        .map(|(on, off, motor)| {
            let window_s = off.saturating_sub(on) as f64 * 1e-6;
            EventMetrics {
                motor,
                onset_us: on,
                end_us: off,
                peak_error_deg: flight_metrics(&rec.truth, Some(on), window_s).peak_error_deg,
                isolation_s: rec
                    .identified_at(motor, on, off)
                    .map(|t| (t - on) as f64 * 1e-6),
            }
        })
        .collect()
}

/// Mean ‖p − p_d‖ over the route, m.
pub fn mean_position_error_m(rec: &FlightRecord) -> f64 {
    flight_metrics(&rec.truth, None, 0.0).mean_position_error_m
}

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct MaxMean {
    pub max: f64,
    pub mean: f64,
}

impl MaxMean {
    /// NaN for no values (a controller that was not flown).
    pub fn of(values: impl IntoIterator<Item = f64>) -> MaxMean {
        let (mut max, mut sum, mut n) = (f64::NEG_INFINITY, 0.0, 0usize);
        for v in values {
            max = max.max(v);
            sum += v;
            n += 1;
        }
        if n == 0 {
            return MaxMean {
                max: f64::NAN,
                mean: f64::NAN,
            };
        }
        MaxMean {
            max,
            mean: sum / n as f64,
        }
    }
}

/// One controller's row of Table I: max and mean over the events of the per-event peaks.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct PeakTableRow {
    pub roll: MaxMean,
    pub pitch: MaxMean,
    pub yaw: MaxMean,
}

impl PeakTableRow {
    pub fn of(events: &[EventMetrics]) -> PeakTableRow {
        PeakTableRow {
            roll: MaxMean::of(events.iter().map(|e| e.peak_error_deg.roll)),
            pitch: MaxMean::of(events.iter().map(|e| e.peak_error_deg.pitch)),
            yaw: MaxMean::of(events.iter().map(|e| e.peak_error_deg.yaw)),
        }
    }
}

/// Fig. 6: |roll|, |pitch|, |yaw| error averaged over the events, aligned on their onsets,
/// one row per recorded instant from the onset to the end of the shortest event.
pub fn mean_error_curves(rec: &FlightRecord) -> Vec<(f64, [f64; 3])> {
    let windows = rec.failure_windows();
    let Some(len_us) = windows.iter().map(|&(on, off, _)| off - on).min() else {
        return Vec::new();
    };
    let per_event: Vec<Vec<&crate::demo::scenario::TruthRow>> = windows
        .iter()
        .map(|&(on, _, _)| {
            rec.truth
                .iter()
                .filter(|r| r.time_us >= on && r.time_us < on + len_us)
                .collect()
        })
        .collect();
    let n = per_event.iter().map(Vec::len).min().unwrap_or(0);
    (0..n)
        .map(|k| {
            let mut sum = [0.0; 3];
            for rows in &per_event {
                let (er, ep, ey) = attitude_error_deg(rows[k]);
                let e = [er, ep, ey];
                for a in 0..3 {
                    sum[a] += e[a].abs();
                }
            }
            let t = (per_event[0][k].time_us - windows[0].0) as f64 * 1e-6;
            (t, sum.map(|s| s / per_event.len() as f64))
        })
        .collect()
}

/// Time from the onset at which the mean yaw error of `curves`, past its peak, is first back
/// within 0.5° (the paper's "recovers to within 0.5° yaw error in 1.86 s"); `None` if never.
pub fn yaw_recovery_s(curves: &[(f64, [f64; 3])]) -> Option<f64> {
    let peak = curves
        .iter()
        .enumerate()
        .max_by(|a, b| a.1 .1[2].total_cmp(&b.1 .1[2]))
        .map(|(k, _)| k)?;
    curves[peak..]
        .iter()
        .find(|(_, e)| e[2] <= YAW_RECOVERED_DEG)
        .map(|(t, _)| *t)
}

/// Time from the onset after which the mean yaw error stays within 0.5° to the end of the
/// window; `None` if it is outside at the end.
pub fn yaw_settled_s(curves: &[(f64, [f64; 3])]) -> Option<f64> {
    let last_out = curves.iter().rposition(|(_, e)| e[2] > YAW_RECOVERED_DEG);
    match last_out {
        None => curves.first().map(|(t, _)| *t),
        Some(k) if k + 1 < curves.len() => Some(curves[k + 1].0),
        Some(_) => None,
    }
}

/// The q-quantile (0..1) of `v` by the nearest-rank method; NaN for none.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let rank = (q.clamp(0.0, 1.0) * s.len() as f64).ceil() as usize;
    s[rank.clamp(1, s.len()) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_and_recovery() {
        let v = [5.0, 1.0, 3.0, 2.0, 4.0];
        assert_eq!(quantile(&v, 0.5), 3.0);
        assert_eq!(quantile(&v, 0.95), 5.0);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert!(quantile(&[], 0.5).is_nan());
        let curve = |ys: &[f64]| -> Vec<(f64, [f64; 3])> {
            ys.iter()
                .enumerate()
                .map(|(k, &y)| (k as f64 * 0.1, [0.0, 0.0, y]))
                .collect()
        };
        let c = curve(&[0.2, 3.0, 1.0, 0.4, 0.6, 0.3, 0.2]);
        let settled = yaw_settled_s(&c).unwrap();
        assert!((settled - 0.5).abs() < 1e-12, "{settled}");
        let back = yaw_recovery_s(&c).unwrap();
        assert!((back - 0.3).abs() < 1e-12, "{back}");
        assert_eq!(yaw_settled_s(&curve(&[0.1, 0.2])), Some(0.0));
        assert_eq!(yaw_settled_s(&curve(&[0.1, 0.7])), None);
        assert_eq!(yaw_recovery_s(&curve(&[0.1, 0.7])), None);
        let m = MaxMean::of([1.0, 3.0]);
        assert_eq!((m.max, m.mean), (3.0, 2.0));
    }
}
