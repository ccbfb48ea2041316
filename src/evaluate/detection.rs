//! The detection stage's delay against its false-alarm rate (issue #20, docs/estimator.md
//! §9): the same innovations, recorded at every estimator update of a flight, run through
//! the CUSUM at every point of a grid of drift ν and threshold h.
//!
//! Up to each run's first alarm, replaying the recorded innovations is exact: nothing the
//! detector says before it feeds back. Its first alarm restarts the ℓ1 sums (estimate/
//! effectiveness.rs `Window`) and speeds the confirmation (run/events.rs), so after it the
//! innovations are those of the shipped setting: a delay is exact, and a false alarm counted
//! after a first one is counted on the shipped setting's flight.

use super::flight::FlightRecord;
use super::monte_carlo::{Distribution, FailureKind, RunOutcome};
use crate::estimate::detect::{Cusum, Innovation};

/// ν, σ.
pub const DRIFTS_SIGMA: [f64; 6] = [2.0, 3.0, 4.0, 6.0, 8.0, 12.0];
/// h, σ·s.
pub const THRESHOLDS_SIGMA_S: [f64; 7] = [0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5];
pub const GRID: usize = DRIFTS_SIGMA.len() * THRESHOLDS_SIGMA_S.len();

/// An alarm later than this after the onset does not count as detecting it, s: the ℓ1
/// identification has long named the motor by then.
pub const DETECTION_WINDOW_S: f64 = 0.5;

/// (ν, h) of grid point k.
pub fn grid_point(k: usize) -> (f64, f64) {
    let n = THRESHOLDS_SIGMA_S.len();
    (DRIFTS_SIGMA[k / n], THRESHOLDS_SIGMA_S[k % n])
}

/// What one flight's innovations give at every grid point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectionOutcome {
    /// Onset to the first update in alarm within `DETECTION_WINDOW_S`, s (0 when an alarm was
    /// already up); None: not detected, or no failure.
    pub delay_s: [Option<f64>; GRID],
    /// Alarms that started in healthy flight on the route (before the onset, or anywhere in a
    /// nominal flight).
    pub false_alarms: [u32; GRID],
    /// The healthy flight they were counted over, s.
    pub healthy_s: f64,
}

/// `rec`'s innovations through the grid. The first failure's onset ends healthy flight.
pub fn outcome(rec: &FlightRecord) -> DetectionOutcome {
    let onset = rec.failure_windows().first().map(|w| w.0);
    let healthy_end = onset.unwrap_or(u64::MAX);
    let last_us = rec.innovations.last().map_or(0, |u| u.0);
    let healthy_s = (healthy_end.min(last_us).saturating_sub(rec.route_start_us)) as f64 * 1e-6;
    let (delay_s, false_alarms) =
        run_grid(&rec.innovations, rec.route_start_us..healthy_end, onset);
    DetectionOutcome {
        delay_s,
        false_alarms,
        healthy_s,
    }
}

/// Updates `(µs, s since the one before, innovation)` through every grid point: per point,
/// the onset's detection delay (see `DetectionOutcome`) and the alarms that started within
/// `healthy` µs.
pub fn run_grid(
    updates: &[(u64, f64, Innovation)],
    healthy: std::ops::Range<u64>,
    onset_us: Option<u64>,
) -> ([Option<f64>; GRID], [u32; GRID]) {
    let window_end = onset_us.map_or(0, |t| t + (DETECTION_WINDOW_S * 1e6) as u64);
    let mut delay_s = [None; GRID];
    let mut false_alarms = [0; GRID];
    for k in 0..GRID {
        let (nu, h) = grid_point(k);
        let mut cusum = Cusum::with(nu, h);
        let mut was = false;
        for &(t, dt, z) in updates {
            let alarm = cusum.update(dt, &z).alarm;
            if alarm && !was && healthy.contains(&t) {
                false_alarms[k] += 1;
            }
            was = alarm;
            if let Some(on) = onset_us {
                if alarm && t >= on && t < window_end {
                    delay_s[k] = Some((t - on) as f64 * 1e-6);
                    break;
                }
            }
        }
    }
    (delay_s, false_alarms)
}

/// One point of the curve over a campaign.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CurvePoint {
    pub drift_sigma: f64,
    pub threshold_sigma_s: f64,
    pub complete_failures: usize,
    pub complete_detected: usize,
    pub complete_delay_s: Distribution,
    pub half_failures: usize,
    pub half_detected: usize,
    pub half_delay_s: Distribution,
    /// Alarms in healthy flight, and per hour of it.
    pub false_alarms: u32,
    pub false_alarms_per_hour: f64,
}

/// The curve over every grid point.
pub fn curve(outcomes: &[RunOutcome]) -> Vec<CurvePoint> {
    let healthy_s: f64 = outcomes.iter().map(|o| o.detection.healthy_s).sum();
    (0..GRID)
        .map(|k| {
            let (drift_sigma, threshold_sigma_s) = grid_point(k);
            let of = |kind: FailureKind| -> (usize, Vec<f64>) {
                let runs: Vec<_> = outcomes
                    .iter()
                    .filter(|o| o.run.failure.is_some_and(|(_, x)| x == kind))
                    .collect();
                let delays = runs.iter().filter_map(|o| o.detection.delay_s[k]).collect();
                (runs.len(), delays)
            };
            let (complete_failures, complete) = of(FailureKind::Complete);
            let (half_failures, half) = of(FailureKind::Half);
            let false_alarms: u32 = outcomes.iter().map(|o| o.detection.false_alarms[k]).sum();
            CurvePoint {
                drift_sigma,
                threshold_sigma_s,
                complete_failures,
                complete_detected: complete.len(),
                complete_delay_s: Distribution::of(&complete),
                half_failures,
                half_detected: half.len(),
                half_delay_s: Distribution::of(&half),
                false_alarms,
                false_alarms_per_hour: false_alarms as f64 * 3600.0 / healthy_s,
            }
        })
        .collect()
}
