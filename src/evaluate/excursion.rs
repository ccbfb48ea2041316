//! How far a failure throws the vehicle off, from the recorded truth: the figures the frame
//! issue (#17) compares with the stock vehicle. Tilt and heading are measured as excursions
//! from their mean over the second before the onset, as the SITL tests measure them, so that a
//! forward-flight trim tilt or a steady heading error is not counted as the failure's doing.
//! A vehicle that reaches the ground ends its window there: what it does lying on it is not a
//! flight figure, and the contact time is reported instead.

use crate::demo::scenario::TruthRow;

/// Below this height the vehicle counts as on the ground, m.
pub const GROUND_CONTACT_M: f64 = 0.3;

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Excursion {
    /// Peak tilt (angle of the body z axis from vertical) minus its mean before the onset, °.
    pub peak_tilt_deg: f64,
    /// Peak |altitude − target altitude|, m.
    pub peak_altitude_error_m: f64,
    /// Peak horizontal distance from the route: the lateral offset from the direction of the
    /// target's travel, or the distance from the hover point when the target is still, m.
    pub peak_cross_track_m: f64,
    /// Peak horizontal distance of the position error from its mean before the onset (a
    /// moving target's steady lag is not the failure's), m.
    pub peak_position_excursion_m: f64,
    /// Peak |heading − its mean before the onset|, °.
    pub peak_yaw_excursion_deg: f64,
    /// Fastest heading change, °/s (over the record's own sample interval).
    pub worst_yaw_rate_dps: f64,
    /// Onset to ground contact, s, when the vehicle came down.
    pub ground_contact_s: Option<f64>,
}

fn tilt_deg(r: &TruthRow) -> f64 {
    let z = r.attitude * nalgebra::Vector3::z();
    z.z.clamp(-1.0, 1.0).acos().to_degrees()
}

fn heading_rad(r: &TruthRow) -> f64 {
    r.attitude.euler_angles().2
}

fn wrap_rad(a: f64) -> f64 {
    use std::f64::consts::PI;
    (a + PI).rem_euclid(2.0 * PI) - PI
}

impl Excursion {
    /// Over `window_s` from `onset_us`; None when the record has no row before the onset.
    pub fn of(truth: &[TruthRow], onset_us: u64, window_s: f64) -> Option<Excursion> {
        let before: Vec<&TruthRow> = truth
            .iter()
            .filter(|r| r.time_us < onset_us && r.time_us + 1_000_000 >= onset_us)
            .collect();
        let last_before = *before.last()?;
        let n = before.len() as f64;
        let tilt0 = before.iter().map(|r| tilt_deg(r)).sum::<f64>() / n;
        // The mean heading as an offset from the last one, so a mean across ±180° is right.
        let h_ref = heading_rad(last_before);
        let heading0 = h_ref
            + before
                .iter()
                .map(|r| wrap_rad(heading_rad(r) - h_ref))
                .sum::<f64>()
                / n;
        let lag0 = before
            .iter()
            .map(|r| (r.position_ned_m - r.position_target_ned_m).xy())
            .sum::<nalgebra::Vector2<f64>>()
            / n;
        let end_us = onset_us + (window_s * 1e6).round() as u64;
        let mut out = Excursion::default();
        let mut prev: Option<&TruthRow> = Some(last_before);
        for r in truth
            .iter()
            .filter(|r| r.time_us >= onset_us && r.time_us <= end_us)
        {
            if -r.position_ned_m.z < GROUND_CONTACT_M {
                out.ground_contact_s = Some((r.time_us - onset_us) as f64 * 1e-6);
                break;
            }
            out.peak_tilt_deg = out.peak_tilt_deg.max(tilt_deg(r) - tilt0);
            let e = r.position_ned_m - r.position_target_ned_m;
            out.peak_altitude_error_m = out.peak_altitude_error_m.max(e.z.abs());
            let lateral = match prev.map(|p| r.position_target_ned_m - p.position_target_ned_m) {
                Some(d) if d.xy().norm() > 1e-6 => {
                    let dir = d.xy().normalize();
                    (e.x * dir.y - e.y * dir.x).abs()
                }
                _ => e.xy().norm(),
            };
            out.peak_cross_track_m = out.peak_cross_track_m.max(lateral);
            out.peak_position_excursion_m =
                out.peak_position_excursion_m.max((e.xy() - lag0).norm());
            let yaw = wrap_rad(heading_rad(r) - heading0).abs().to_degrees();
            out.peak_yaw_excursion_deg = out.peak_yaw_excursion_deg.max(yaw);
            if let Some(p) = prev {
                let dt = (r.time_us - p.time_us) as f64 * 1e-6;
                if dt > 0.0 {
                    let rate = wrap_rad(heading_rad(r) - heading_rad(p)).abs().to_degrees() / dt;
                    out.worst_yaw_rate_dps = out.worst_yaw_rate_dps.max(rate);
                }
            }
            prev = Some(r);
        }
        Some(out)
    }
}
