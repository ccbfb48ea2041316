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

#[cfg(test)]
mod tests {
    use super::*;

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
