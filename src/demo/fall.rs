//! What the demo reports of a flight that cannot go on (a quad-X that lost a motor): how soon
//! the parachute went, what the vehicle had lost by then, and how hard it met the ground.

use super::scenario::TruthRow;

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct FallMetrics {
    /// Onset to the release, s; `None`: never released.
    pub release_s: Option<f64>,
    /// Altitude at the onset less the altitude at the release (or the lowest recorded when
    /// there was none), m.
    pub altitude_lost_m: f64,
    /// The largest tilt from level, onset to release (or to the ground), deg.
    pub tilt_deg: f64,
    /// Speed at ground contact, m/s; `None`: still in the air when the flight ended.
    pub impact_mps: Option<f64>,
    /// Onset to ground contact, s.
    pub ground_s: Option<f64>,
}

fn tilt_deg(r: &TruthRow) -> f64 {
    let z = r.attitude * nalgebra::Vector3::z();
    z.z.clamp(-1.0, 1.0).acos().to_degrees()
}

/// The figures from the truth between the onset and the release or the ground.
pub fn fall_metrics(
    truth: &[TruthRow],
    onset_us: Option<u64>,
    released_us: Option<u64>,
    landed: Option<(u64, f64)>,
) -> FallMetrics {
    let Some(t0) = onset_us else {
        return FallMetrics::default();
    };
    let end_us = released_us.or(landed.map(|l| l.0)).unwrap_or(u64::MAX);
    let span: Vec<&TruthRow> = truth
        .iter()
        .filter(|r| r.time_us >= t0 && r.time_us <= end_us)
        .collect();
    let altitude = |r: &TruthRow| -r.position_ned_m.z;
    let at_onset = truth
        .iter()
        .rev()
        .find(|r| r.time_us <= t0)
        .or(span.first().copied())
        .map_or(f64::NAN, altitude);
    let lowest = span
        .iter()
        .map(|r| altitude(r))
        .fold(f64::INFINITY, f64::min);
    let seconds = |t: u64| t.saturating_sub(t0) as f64 * 1e-6;
    FallMetrics {
        release_s: released_us.map(seconds),
        altitude_lost_m: if lowest.is_finite() {
            at_onset - lowest
        } else {
            f64::NAN
        },
        tilt_deg: span.iter().map(|r| tilt_deg(r)).fold(0.0, f64::max),
        impact_mps: landed.map(|l| l.1),
        ground_s: landed.map(|l| seconds(l.0)),
    }
}
