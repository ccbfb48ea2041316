//! The rotor drag a failing rotor takes with it, as part of the fault model's column.
//!
//! Each rotor's momentum drag, −k·√T·v_air at the rotor (the vehicle file's `rotor_drag_k`:
//! the law of ArduPilot SITL's SIM_Motor.cpp and of the embedded simulator), goes when its
//! thrust goes. In forward flight that is most of what a dead rotor changes in yaw: on the
//! 9.4 kg octocopter at 7.5 m/s an outboard rotor's drag, 2.3 N at 0.785 m from the centre,
//! makes up to 1.8 N·m, ten times its reaction torque. Without it B0's columns explain a dead
//! rotor at speed better by its neighbours (docs/estimator.md, "Rotor drag in the fault model").

use nalgebra::{Matrix2, UnitQuaternion, Vector2, Vector3};

use crate::model::MAX_MOTORS;

/// Commands below this are taken at it when the drag's wrench is turned into a column per unit
/// command: √T/u grows without bound towards 0, while the wrench itself vanishes.
const MIN_COMMAND: f64 = 0.02;

/// Below this command a rotor's drag column fades out, linearly to 0 at a zero command. There its
/// thrust column (∝ u) says little about η, but its drag column (∝ √u) still offers the fit a
/// yaw moment for the price of one motor's ℓ1: in tests/learn_dataset.rs, a hard yaw manoeuvre
/// in 6 m/s of wind with four rotors at 0.01–0.02 command, a healthy motor 8 read η̂ = 0 for a
/// second. The window is narrow: faded below 0.05 that flight still read a failure; faded below
/// 0.2, `nfft evaluate --quick`'s PX4-style flights isolated 1 of 4 outboard failures (likely:
/// that allocation leaves the dead rotor at a low command, and at speed its drag names it).
/// The pair table and the campaign give the same figures at 0.1 and 0.2.
const FULL_DRAG_COMMAND: f64 = 0.1;

/// Below this |det| of the map from horizontal wind to body x, y airspeed (tilted past ~72°)
/// the wind is not solved for.
const MIN_LEVEL: f64 = 0.3;

/// The vehicle's drag laws: the rotors' k and positions (body FRD, m), and the body's ½ρ·CdA.
#[derive(Clone, Debug, PartialEq)]
pub struct RotorDrag {
    k: f64,
    positions_m: Vec<Vector3<f64>>,
    body_q: f64,
}

impl RotorDrag {
    /// No rotor drag (the fault model is B0 alone).
    pub fn none() -> Self {
        RotorDrag {
            k: 0.0,
            positions_m: Vec::new(),
            body_q: 0.0,
        }
    }

    /// `body_q` is ½ρ·CdA of the body, N/(m/s)², on each axis.
    pub fn new(k: f64, positions_m: Vec<Vector3<f64>>, body_q: f64) -> Self {
        let finite_positive = |x: f64| if x.is_finite() && x > 0.0 { x } else { 0.0 };
        RotorDrag {
            k: finite_positive(k),
            positions_m,
            body_q: finite_positive(body_q),
        }
    }

    pub fn from_vehicle(vehicle: &crate::model::Vehicle) -> Self {
        let aero = &vehicle.aero;
        Self::new(
            aero.rotor_drag_k,
            vehicle.rotors().iter().map(|r| r.position_m).collect(),
            0.5 * aero.air_density_kg_m3 * aero.body_drag_area_m2,
        )
    }

    /// The horizontal wind (NED, m/s) that the aerodynamic force the accelerometer measures
    /// says, this instant. With level rotors the body x and y force is drag alone,
    /// F = −(k·Σ√T_i)·v − ½ρCdA·v|v| on each axis, which gives the body x and y airspeed; the
    /// horizontal wind that makes the ground speed `v_ned` that airspeed follows. A drag law
    /// off by a factor makes airspeeds off by its inverse, so the drag the columns carry stays
    /// near what was measured. None where the force gives no answer (no drag law, tilted past
    /// ~72°, non-finite input).
    pub fn wind_ned(
        &self,
        force_body_n: &Vector3<f64>,
        thrust_n: &[f64; MAX_MOTORS],
        body_to_ned: &UnitQuaternion<f64>,
        v_ned: &Vector3<f64>,
    ) -> Option<Vector3<f64>> {
        let lin: f64 = self.k
            * thrust_n
                .iter()
                .take(self.positions_m.len())
                .map(|t| t.max(0.0).sqrt())
                .sum::<f64>();
        let finite = force_body_n
            .iter()
            .chain(v_ned.iter())
            .all(|v| v.is_finite());
        if !(finite && (lin > 0.0 || self.body_q > 0.0)) {
            return None;
        }
        let airspeed = |f: f64| -> f64 {
            let a = f.abs();
            let v = if self.body_q > 0.0 {
                (-lin + (lin * lin + 4.0 * self.body_q * a).sqrt()) / (2.0 * self.body_q)
            } else {
                a / lin
            };
            -v.copysign(f)
        };
        let air_xy = Vector2::new(airspeed(force_body_n.x), airspeed(force_body_n.y));
        // Body x, y airspeed = P·(v − w) with w = (w_n, w_e, 0) and P the top left of Rᵀ.
        let rt = body_to_ned.to_rotation_matrix().matrix().transpose();
        let p = Matrix2::new(rt[(0, 0)], rt[(0, 1)], rt[(1, 0)], rt[(1, 1)]);
        if p.determinant().abs() < MIN_LEVEL {
            return None;
        }
        let ground = body_to_ned.inverse_transform_vector(v_ned);
        let w = p.try_inverse()? * (Vector2::new(ground.x, ground.y) - air_xy);
        Some(Vector3::new(w.x, w.y, 0.0))
    }

    pub fn is_none(&self) -> bool {
        self.k == 0.0 || self.positions_m.is_empty()
    }

    /// Offsets to the fault model's columns [thrust, roll, pitch, yaw] such that offset_i·u_i
    /// is the wrench of rotor i's drag when it makes `thrust_n[i]` in the air `v_air_body`
    /// (the rotors' own motion through it, ω × r, is left out: it is small and noisy). η̂
    /// scales the thrust and the drag goes as √T, so the column is the chord from a dead
    /// rotor to a healthy one: exact at both ends, a partial loss keeps more drag than it says.
    pub fn columns(
        &self,
        v_air_body: &Vector3<f64>,
        u: &[f64; MAX_MOTORS],
        thrust_n: &[f64; MAX_MOTORS],
        out: &mut [[f64; 4]; MAX_MOTORS],
    ) {
        *out = [[0.0; 4]; MAX_MOTORS];
        if self.is_none() || !v_air_body.iter().all(|v| v.is_finite()) {
            return;
        }
        for (i, r) in self.positions_m.iter().enumerate().take(MAX_MOTORS) {
            let t = thrust_n[i];
            if !(t.is_finite() && t > 0.0 && u[i].is_finite()) {
                continue;
            }
            let drag = -v_air_body * (self.k * t.sqrt());
            let moment = r.cross(&drag);
            let per_u = 1.0 / u[i].max(MIN_COMMAND);
            out[i] = [
                -drag.z * per_u,
                moment.x * per_u,
                moment.y * per_u,
                moment.z * per_u,
            ];
        }
    }
}

/// The drag columns as the fault model takes them: faded below `FULL_DRAG_COMMAND`. The healthy
/// rotors' drag, net of which y is measured, keeps the full columns.
pub fn fade_low_commands(columns: &mut [[f64; 4]; MAX_MOTORS], u: &[f64; MAX_MOTORS]) {
    for (c, &u) in columns.iter_mut().zip(u) {
        let w = if u.is_finite() {
            (u / FULL_DRAG_COMMAND).clamp(0.0, 1.0)
        } else {
            0.0
        };
        for v in c.iter_mut() {
            *v *= w;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn octo_front_right() -> RotorDrag {
        // One rotor ahead and to the right, one behind and to the left.
        RotorDrag::new(
            0.09,
            vec![Vector3::new(0.5, 0.5, 0.0), Vector3::new(-0.5, -0.5, 0.0)],
            0.15,
        )
    }

    #[test]
    fn a_column_times_its_command_is_the_rotor_drag_wrench() {
        let d = octo_front_right();
        let mut u = [0.0; MAX_MOTORS];
        let mut t = [0.0; MAX_MOTORS];
        u[0] = 0.4;
        t[0] = 12.0;
        let v = Vector3::new(7.5, 0.0, 2.0);
        let mut out = [[0.0; 4]; MAX_MOTORS];
        d.columns(&v, &u, &t, &mut out);
        let drag = -v * (0.09 * 12f64.sqrt());
        let moment = Vector3::new(0.5, 0.5, 0.0).cross(&drag);
        assert!((out[0][0] * 0.4 - (-drag.z)).abs() < 1e-12);
        assert!((out[0][3] * 0.4 - moment.z).abs() < 1e-12);
        // A right-hand rotor's drag in forward flight yaws the nose right (FRD: +z).
        assert!(out[0][3] > 0.0);
        // A rotor making no thrust has no drag to lose.
        assert_eq!(out[1], [0.0; 4]);
    }

    #[test]
    fn the_wind_is_read_back_from_the_drag_it_makes() {
        let d = octo_front_right();
        let mut t = [0.0; MAX_MOTORS];
        t[0] = 12.0;
        t[1] = 10.0;
        let lin = 0.09 * (12f64.sqrt() + 10f64.sqrt());
        // Pitched 15° nose down, flying north at 7.5 m/s into a wind of 2 m/s from the north
        // and 2 m/s from the west.
        let q = UnitQuaternion::from_euler_angles(0.05, -0.26, 0.3);
        let v_ned = Vector3::new(7.5, 0.0, 0.3);
        let wind = Vector3::new(-2.0, 2.0, 0.0);
        let air = q.inverse_transform_vector(&(v_ned - wind));
        let force = Vector3::new(
            -(lin * air.x + 0.15 * air.x * air.x.abs()),
            -(lin * air.y + 0.15 * air.y * air.y.abs()),
            -30.0,
        );
        let got = d.wind_ned(&force, &t, &q, &v_ned).expect("a wind");
        assert!((got - wind).norm() < 1e-9, "{got} against {wind}");
        assert!(RotorDrag::none().wind_ned(&force, &t, &q, &v_ned).is_none());
        let on_its_side = UnitQuaternion::from_euler_angles(1.4, 0.0, 0.0);
        assert!(d.wind_ned(&force, &t, &on_its_side, &v_ned).is_none());
    }

    #[test]
    fn at_rest_or_without_a_law_there_is_no_offset() {
        let mut u = [0.4; MAX_MOTORS];
        u[1] = 0.5;
        let t = [12.0; MAX_MOTORS];
        let mut out = [[1.0; 4]; MAX_MOTORS];
        octo_front_right().columns(&Vector3::zeros(), &u, &t, &mut out);
        assert!(out.iter().flatten().all(|&x| x == 0.0));
        out = [[1.0; 4]; MAX_MOTORS];
        RotorDrag::none().columns(&Vector3::new(5.0, 0.0, 0.0), &u, &t, &mut out);
        assert!(out.iter().flatten().all(|&x| x == 0.0));
        octo_front_right().columns(&Vector3::new(f64::NAN, 0.0, 0.0), &u, &t, &mut out);
        assert!(out.iter().flatten().all(|&x| x == 0.0));
    }

    #[test]
    fn a_rotor_near_zero_command_has_no_drag_column() {
        let mut cols = [[1.0, 2.0, -3.0, 4.0]; MAX_MOTORS];
        let mut u = [0.5; MAX_MOTORS];
        u[0] = 0.0;
        u[1] = 0.5 * FULL_DRAG_COMMAND;
        u[2] = FULL_DRAG_COMMAND;
        u[3] = f64::NAN;
        fade_low_commands(&mut cols, &u);
        assert_eq!(cols[0], [0.0; 4]);
        assert_eq!(cols[1], [0.5, 1.0, -1.5, 2.0]);
        assert_eq!(cols[2], [1.0, 2.0, -3.0, 4.0]);
        assert_eq!(cols[3], [0.0; 4]);
        assert_eq!(cols[4], [1.0, 2.0, -3.0, 4.0]);
    }
}
