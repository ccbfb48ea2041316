//! Guided set-points over time: hover, constant velocity, the paper's rectangle, a figure-8.

use nalgebra::Vector3;

use super::fc::GuidedCommand;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Trajectory {
    /// Hold a position.
    Hover {
        position_ned_m: Vector3<f64>,
        yaw_rad: f64,
    },
    /// Fly a velocity (guided velocity control; altitude held by the integrated target).
    Velocity {
        velocity_ned_mps: Vector3<f64>,
        yaw_rad: f64,
    },
    /// A rectangle from `origin`: `north_m` north, `east_m` east, back south, back west, at
    /// `speed_mps` (the paper flies 7.5 m/s), repeated.
    Rectangle {
        origin_ned_m: Vector3<f64>,
        north_m: f64,
        east_m: f64,
        speed_mps: f64,
        yaw_rad: f64,
    },
    /// The rectangle flown as a vehicle can fly it: corners rounded to `corner_radius_m` at
    /// constant speed (centripetal v²/r), and the speed ramped from hover over `ramp_s`
    /// (constant tangential acceleration). It starts at `origin` heading north and spans
    /// `north_m` × `east_m`: north from −r to north_m − r, east from 0 to east_m. Position,
    /// velocity and acceleration are consistent, so a tracking error is the vehicle's, not
    /// the reference's.
    RoundedRectangle {
        origin_ned_m: Vector3<f64>,
        north_m: f64,
        east_m: f64,
        speed_mps: f64,
        corner_radius_m: f64,
        ramp_s: f64,
        yaw_rad: f64,
    },
    /// A figure-8 (lemniscate of Gerono) about `center`: ±radius north, ±radius/2 east.
    Figure8 {
        center_ned_m: Vector3<f64>,
        radius_m: f64,
        period_s: f64,
        yaw_rad: f64,
    },
}

impl Trajectory {
    /// The set-point `t_s` seconds after the trajectory started.
    pub fn command(&self, t_s: f64) -> GuidedCommand {
        match *self {
            Trajectory::Hover {
                position_ned_m,
                yaw_rad,
            } => GuidedCommand {
                position_ned_m: Some(position_ned_m),
                yaw_rad: Some(yaw_rad),
                ..Default::default()
            },
            Trajectory::Velocity {
                velocity_ned_mps,
                yaw_rad,
            } => GuidedCommand {
                velocity_ned_mps: Some(velocity_ned_mps),
                yaw_rad: Some(yaw_rad),
                ..Default::default()
            },
            Trajectory::Rectangle {
                origin_ned_m,
                north_m,
                east_m,
                speed_mps,
                yaw_rad,
            } => {
                let (n, e) = (north_m.abs().max(1e-3), east_m.abs().max(1e-3));
                let perimeter = 2.0 * (n + e);
                let s = (speed_mps * t_s.max(0.0)).rem_euclid(perimeter);
                let (off, dir) = if s < n {
                    (Vector3::new(s, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0))
                } else if s < n + e {
                    (Vector3::new(n, s - n, 0.0), Vector3::new(0.0, 1.0, 0.0))
                } else if s < 2.0 * n + e {
                    (
                        Vector3::new(n - (s - n - e), e, 0.0),
                        Vector3::new(-1.0, 0.0, 0.0),
                    )
                } else {
                    (
                        Vector3::new(0.0, e - (s - 2.0 * n - e), 0.0),
                        Vector3::new(0.0, -1.0, 0.0),
                    )
                };
                GuidedCommand {
                    position_ned_m: Some(origin_ned_m + off),
                    velocity_ned_mps: Some(dir * speed_mps),
                    accel_ned_mps2: Some(Vector3::zeros()),
                    yaw_rad: Some(yaw_rad),
                }
            }
            Trajectory::RoundedRectangle {
                origin_ned_m,
                north_m,
                east_m,
                speed_mps,
                corner_radius_m,
                ramp_s,
                yaw_rad,
            } => {
                let t = t_s.max(0.0);
                let ramp = ramp_s.max(0.0);
                // Arc length, speed and tangential acceleration along the path.
                let (s, v, a_t) = if t < ramp {
                    (
                        0.5 * speed_mps * t * t / ramp,
                        speed_mps * t / ramp,
                        speed_mps / ramp,
                    )
                } else {
                    (speed_mps * (t - 0.5 * ramp), speed_mps, 0.0)
                };
                let (p, dir, turning) = rounded_rectangle_at(north_m, east_m, corner_radius_m, s);
                let r = corner_radius_m
                    .min(0.5 * north_m.abs())
                    .min(0.5 * east_m.abs())
                    .max(1e-3);
                // Turning right: the centre is on the right, +90° from the heading in NED.
                let right = Vector3::new(-dir.y, dir.x, 0.0);
                let centripetal = if turning {
                    right * (v * v / r)
                } else {
                    Vector3::zeros()
                };
                GuidedCommand {
                    position_ned_m: Some(origin_ned_m + p),
                    velocity_ned_mps: Some(dir * v),
                    accel_ned_mps2: Some(dir * a_t + centripetal),
                    yaw_rad: Some(yaw_rad),
                }
            }
            Trajectory::Figure8 {
                center_ned_m,
                radius_m,
                period_s,
                yaw_rad,
            } => {
                let w = 2.0 * std::f64::consts::PI / period_s.max(1.0);
                let (s, c) = (w * t_s).sin_cos();
                let (s2, c2) = (2.0 * w * t_s).sin_cos();
                let r = radius_m;
                GuidedCommand {
                    position_ned_m: Some(center_ned_m + Vector3::new(r * s, 0.5 * r * s2, 0.0)),
                    velocity_ned_mps: Some(Vector3::new(r * w * c, r * w * c2, 0.0)),
                    accel_ned_mps2: Some(Vector3::new(-r * w * w * s, -2.0 * r * w * w * s2, 0.0)),
                    yaw_rad: Some(yaw_rad),
                }
            }
        }
    }
}

/// Point, unit heading and whether it is on a corner arc, at arc length `s` (wrapped) along
/// the rounded rectangle of `Trajectory::RoundedRectangle`, relative to its start.
fn rounded_rectangle_at(
    north_m: f64,
    east_m: f64,
    radius_m: f64,
    s: f64,
) -> (Vector3<f64>, Vector3<f64>, bool) {
    let (n, e) = (north_m.abs().max(1e-3), east_m.abs().max(1e-3));
    let r = radius_m.min(0.5 * n).min(0.5 * e).max(1e-3);
    let (ln, le) = (n - 2.0 * r, e - 2.0 * r);
    let arc = 0.5 * std::f64::consts::PI * r;
    let perimeter = 2.0 * (ln + le) + 4.0 * arc;
    let mut s = s.rem_euclid(perimeter);
    // Legs in order: north, arc, east, arc, south, arc, west, arc; each starts at `start`
    // with heading angle `psi` (clockwise from north).
    let mut start = Vector3::zeros();
    let mut psi: f64 = 0.0;
    for leg in 0..8 {
        let heading = Vector3::new(psi.cos(), psi.sin(), 0.0);
        let right = Vector3::new(-heading.y, heading.x, 0.0);
        if leg % 2 == 0 {
            let len = if leg % 4 == 0 { ln } else { le };
            if s <= len {
                return (start + heading * s, heading, false);
            }
            s -= len;
            start += heading * len;
        } else {
            let centre = start + right * r;
            if s <= arc || leg == 7 {
                let th = (s / r).min(0.5 * std::f64::consts::PI);
                let h = psi + th;
                let dir = Vector3::new(h.cos(), h.sin(), 0.0);
                // From the centre the vehicle sits at −right(h)·r.
                let p = centre - Vector3::new(-dir.y, dir.x, 0.0) * r;
                return (p, dir, true);
            }
            s -= arc;
            start = centre + heading * r;
            psi += 0.5 * std::f64::consts::PI;
        }
    }
    (start, Vector3::new(psi.cos(), psi.sin(), 0.0), false)
}

/// Length of one lap of `Trajectory::RoundedRectangle`, m.
pub fn rounded_rectangle_perimeter(north_m: f64, east_m: f64, radius_m: f64) -> f64 {
    let (n, e) = (north_m.abs().max(1e-3), east_m.abs().max(1e-3));
    let r = radius_m.min(0.5 * n).min(0.5 * e).max(1e-3);
    2.0 * (n + e) - 8.0 * r + 2.0 * std::f64::consts::PI * r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounded_rectangle_is_smooth_and_its_derivatives_agree() {
        let tr = Trajectory::RoundedRectangle {
            origin_ned_m: Vector3::new(0.0, 0.0, -10.0),
            north_m: 90.0,
            east_m: 30.0,
            speed_mps: 7.5,
            corner_radius_m: 12.0,
            ramp_s: 3.0,
            yaw_rad: 0.0,
        };
        let lap = 3.0 + rounded_rectangle_perimeter(90.0, 30.0, 12.0) / 7.5;
        let dt = 1e-3;
        let mut worst_v: f64 = 0.0;
        let mut worst_a: f64 = 0.0;
        let mut t = 0.0;
        while t < lap + 5.0 {
            let c = |t: f64| tr.command(t);
            let (p0, p1) = (
                c(t).position_ned_m.unwrap(),
                c(t + dt).position_ned_m.unwrap(),
            );
            let (v0, v1) = (
                c(t).velocity_ned_mps.unwrap(),
                c(t + dt).velocity_ned_mps.unwrap(),
            );
            let vm = (v0 + v1) * 0.5;
            worst_v = worst_v.max(((p1 - p0) / dt - vm).norm());
            // Acceleration jumps where an arc meets a straight; compare away from the joints.
            let a0 = c(t).accel_ned_mps2.unwrap();
            let a1 = c(t + dt).accel_ned_mps2.unwrap();
            if (a1 - a0).norm() < 0.1 {
                worst_a = worst_a.max(((v1 - v0) / dt - a0).norm());
            }
            t += dt;
        }
        assert!(
            worst_v < 1e-3,
            "velocity disagrees with position by {worst_v}"
        );
        assert!(
            worst_a < 0.05,
            "acceleration disagrees with velocity by {worst_a}"
        );
        // One lap (after the ramp) ends where it began, heading north again.
        let end = tr.command(lap);
        let start_speed = tr.command(3.0).position_ned_m.unwrap();
        assert!((end.position_ned_m.unwrap() - start_speed).norm() < 1e-6);
        let v = end.velocity_ned_mps.unwrap();
        assert!((v - Vector3::new(7.5, 0.0, 0.0)).norm() < 1e-9, "{v}");
        // The lap spans north −r..N−r and east 0..E.
        let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
        let mut t = 3.0;
        while t < lap {
            let p = tr.command(t).position_ned_m.unwrap();
            lo = lo.inf(&p);
            hi = hi.sup(&p);
            t += 0.01;
        }
        assert!(
            (lo.x + 12.0).abs() < 0.01 && (hi.x - 78.0).abs() < 0.01,
            "{lo} {hi}"
        );
        assert!(lo.y.abs() < 0.01 && (hi.y - 30.0).abs() < 0.01, "{lo} {hi}");
    }

    #[test]
    fn rectangle_and_figure8_are_continuous_in_position() {
        let rect = Trajectory::Rectangle {
            origin_ned_m: Vector3::zeros(),
            north_m: 30.0,
            east_m: 15.0,
            speed_mps: 7.5,
            yaw_rad: 0.0,
        };
        let fig = Trajectory::Figure8 {
            center_ned_m: Vector3::zeros(),
            radius_m: 10.0,
            period_s: 20.0,
            yaw_rad: 0.0,
        };
        for tr in [rect, fig] {
            let mut last = tr.command(0.0).position_ned_m.unwrap();
            for k in 1..4000 {
                let p = tr.command(k as f64 * 0.01).position_ned_m.unwrap();
                assert!((p - last).norm() < 0.2, "{tr:?} jumps at {k}");
                last = p;
            }
        }
        // One lap of the rectangle returns to the origin.
        let p = rect.command(90.0 / 7.5).position_ned_m.unwrap();
        assert!(p.norm() < 1e-9);
    }
}
