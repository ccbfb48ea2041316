//! What a failure did to the flight, from the vehicle's own telemetry over a window of
//! vehicle time: tilt, yaw and cross-track excursions, altitude error.

use super::gcs::{Setpoint, Truth};

#[derive(Clone, Copy, Debug, Default)]
pub struct Excursion {
    /// Largest angle of the body z axis from where it pointed in the second before onset, deg.
    pub tilt_deg: f64,
    /// Largest absolute tilt from vertical, deg (includes the cruise tilt in forward flight).
    pub abs_tilt_deg: f64,
    /// Largest heading error from the commanded heading, deg.
    pub yaw_deg: f64,
    /// Largest heading change from the mean heading error of the second before onset, deg: what
    /// the failure did to yaw. SITL flies forward with a steady 0.5–1.1° heading error of its
    /// own that differs from run to run, and it sits inside `yaw_deg`.
    pub yaw_excursion_deg: f64,
    /// Largest horizontal distance from the path: from the hold point in hover, perpendicular
    /// to the line in forward flight, m.
    pub cross_track_m: f64,
    /// Largest altitude error from the commanded altitude, m.
    pub altitude_m: f64,
    /// Ground speed at onset, m/s.
    pub speed_mps: f64,
    /// Fastest heading change between consecutive ATTITUDE samples, deg/s.
    pub worst_yaw_rate_dps: f64,
}

fn body_z(roll: f64, pitch: f64) -> [f64; 3] {
    // Third column of Rz·Ry·Rx without yaw's rotation of the horizontal part, which the angle
    // to a reference measured the same way does not need.
    [
        roll.cos() * pitch.sin(),
        -roll.sin(),
        roll.cos() * pitch.cos(),
    ]
}

fn body_z_ned(roll: f64, pitch: f64, yaw: f64) -> [f64; 3] {
    let b = body_z(roll, pitch);
    let (s, c) = yaw.sin_cos();
    [c * b[0] - s * b[1], s * b[0] + c * b[1], b[2]]
}

fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    let dot: f64 = (0..3).map(|i| a[i] * b[i]).sum();
    let na = (0..3).map(|i| a[i] * a[i]).sum::<f64>().sqrt();
    let nb = (0..3).map(|i| b[i] * b[i]).sum::<f64>().sqrt();
    (dot / (na * nb)).clamp(-1.0, 1.0).acos().to_degrees()
}

pub fn wrap_pi(a: f64) -> f64 {
    let mut x = a % std::f64::consts::TAU;
    if x > std::f64::consts::PI {
        x -= std::f64::consts::TAU;
    }
    if x < -std::f64::consts::PI {
        x += std::f64::consts::TAU;
    }
    x
}

/// The excursions over [from_ms, to_ms] against the setpoint flown then.
pub fn excursion(truth: &Truth, sp: &Setpoint, from_ms: u64, to_ms: u64) -> Excursion {
    let before: Vec<_> = truth
        .attitude
        .iter()
        .filter(|a| a.t_ms + 1000 >= from_ms && a.t_ms < from_ms)
        .collect();
    assert!(!before.is_empty(), "no attitude before {from_ms} ms");
    let heading_error = |a: &super::gcs::Attitude| wrap_pi(a.yaw - sp.at(a.t_ms).2);
    let heading_before = before.iter().map(|a| heading_error(a)).sum::<f64>() / before.len() as f64;
    let before: Vec<_> = before
        .iter()
        .map(|a| body_z_ned(a.roll, a.pitch, a.yaw))
        .collect();
    let mut reference = [0.0; 3];
    for z in &before {
        for i in 0..3 {
            reference[i] += z[i] / before.len() as f64;
        }
    }
    let mut e = Excursion::default();
    let mut previous: Option<&super::gcs::Attitude> = None;
    for a in truth
        .attitude
        .iter()
        .filter(|a| a.t_ms >= from_ms && a.t_ms <= to_ms)
    {
        if let Some(p) = previous.filter(|p| a.t_ms > p.t_ms) {
            let rate =
                wrap_pi(a.yaw - p.yaw).abs().to_degrees() / ((a.t_ms - p.t_ms) as f64 * 1e-3);
            e.worst_yaw_rate_dps = e.worst_yaw_rate_dps.max(rate);
        }
        previous = Some(a);
        let z = body_z_ned(a.roll, a.pitch, a.yaw);
        e.tilt_deg = e.tilt_deg.max(angle_deg(z, reference));
        e.abs_tilt_deg = e.abs_tilt_deg.max(angle_deg(z, [0.0, 0.0, 1.0]));
        let error = heading_error(a);
        e.yaw_deg = e.yaw_deg.max(error.abs().to_degrees());
        e.yaw_excursion_deg = e
            .yaw_excursion_deg
            .max(wrap_pi(error - heading_before).abs().to_degrees());
    }
    for p in truth
        .position
        .iter()
        .filter(|p| p.t_ms >= from_ms && p.t_ms <= to_ms)
    {
        let (target, vel, _) = sp.at(p.t_ms);
        let d = [p.ned[0] - target[0], p.ned[1] - target[1]];
        let speed = vel[0].hypot(vel[1]);
        let cross = if speed > 0.5 {
            (d[0] * vel[1] - d[1] * vel[0]).abs() / speed
        } else {
            d[0].hypot(d[1])
        };
        e.cross_track_m = e.cross_track_m.max(cross);
        e.altitude_m = e.altitude_m.max((p.ned[2] - target[2]).abs());
    }
    if let Some(p) = truth.position.iter().rev().find(|p| p.t_ms <= from_ms) {
        e.speed_mps = p.vel[0].hypot(p.vel[1]);
    }
    e
}
