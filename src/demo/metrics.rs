//! What the demo reports of a flight: peak attitude errors during the failure, mean position
//! error over the rectangle, from the recorded ground truth.

use super::scenario::TruthRow;

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct PeakErrorDeg {
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct FlightMetrics {
    pub peak_error_deg: PeakErrorDeg,
    pub mean_position_error_m: f64,
    /// The same peaks over the `RECOVERY_WINDOW_S` after the motor came back.
    pub recovery_peak_error_deg: PeakErrorDeg,
}

/// How long after the motor's restore the recovery transient is watched, s.
pub const RECOVERY_WINDOW_S: f64 = 3.0;

fn peak_errors(truth: &[TruthRow], from_us: u64, to_us: u64) -> PeakErrorDeg {
    let mut peak = PeakErrorDeg::default();
    for r in truth
        .iter()
        .filter(|r| r.time_us >= from_us && r.time_us <= to_us)
    {
        let (er, ep, ey) = attitude_error_deg(r);
        peak.roll = peak.roll.max(er.abs());
        peak.pitch = peak.pitch.max(ep.abs());
        peak.yaw = peak.yaw.max(ey.abs());
    }
    peak
}

/// Roll, pitch and yaw of the attitude error target⁻¹·actual, degrees.
pub fn attitude_error_deg(r: &TruthRow) -> (f64, f64, f64) {
    let (er, ep, ey) = (r.attitude_target.inverse() * r.attitude).euler_angles();
    (er.to_degrees(), ep.to_degrees(), ey.to_degrees())
}

/// Peak |roll|, |pitch|, |yaw| of the attitude error (target⁻¹·actual, as Euler angles) from
/// the onset to `window_s` after it (the paper's Table I: the failure event), and over the
/// recovery after the restore the truth records; mean ‖p − p_d‖ over the rectangle.
pub fn flight_metrics(truth: &[TruthRow], onset_us: Option<u64>, window_s: f64) -> FlightMetrics {
    let mut peak = PeakErrorDeg::default();
    let mut recovery = PeakErrorDeg::default();
    if let Some(t0) = onset_us {
        peak = peak_errors(truth, t0, t0 + (window_s * 1e6) as u64);
        let restored = truth
            .iter()
            .find(|r| r.time_us > t0 && !r.failure_active)
            .map(|r| r.time_us);
        if let Some(t1) = restored {
            recovery = peak_errors(truth, t1, t1 + (RECOVERY_WINDOW_S * 1e6) as u64);
        }
    }
    let rect: Vec<f64> = truth
        .iter()
        .filter(|r| r.phase_rectangle)
        .map(|r| (r.position_ned_m - r.position_target_ned_m).norm())
        .collect();
    let mean = if rect.is_empty() {
        f64::NAN
    } else {
        rect.iter().sum::<f64>() / rect.len() as f64
    };
    FlightMetrics {
        peak_error_deg: peak,
        mean_position_error_m: mean,
        recovery_peak_error_deg: recovery,
    }
}
