//! 6-DoF rigid body: NED position and velocity, body→NED quaternion, body rates; RK4 step.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use crate::model::vehicle::GRAVITY_MSS;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_mps: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    pub rate_body_radps: Vector3<f64>,
}

impl BodyState {
    pub fn at_rest(position_ned_m: Vector3<f64>, yaw_rad: f64) -> BodyState {
        BodyState {
            position_ned_m,
            velocity_ned_mps: Vector3::zeros(),
            attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
            rate_body_radps: Vector3::zeros(),
        }
    }
}

/// Non-gravitational force and torque on the body, both in body axes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Wrench {
    pub force_body_n: Vector3<f64>,
    pub torque_body_nm: Vector3<f64>,
}

#[derive(Clone, Copy)]
struct Deriv {
    dp: Vector3<f64>,
    dv: Vector3<f64>,
    dq: Quaternion<f64>,
    dw: Vector3<f64>,
}

/// Mass properties of the body.
#[derive(Clone, Copy, Debug)]
pub struct MassProps {
    pub mass_kg: f64,
    pub inertia: Matrix3<f64>,
    pub inertia_inv: Matrix3<f64>,
}

fn deriv(s: &BodyState, m: &MassProps, w: &Wrench) -> Deriv {
    let g = Vector3::new(0.0, 0.0, GRAVITY_MSS);
    let dv = s.attitude * (w.force_body_n / m.mass_kg) + g;
    let om = s.rate_body_radps;
    let dq = s.attitude.quaternion() * Quaternion::new(0.0, om.x, om.y, om.z) * 0.5;
    let dw = m.inertia_inv * (w.torque_body_nm - om.cross(&(m.inertia * om)));
    Deriv {
        dp: s.velocity_ned_mps,
        dv,
        dq,
        dw,
    }
}

fn advance(s: &BodyState, d: &Deriv, h: f64) -> BodyState {
    let q = s.attitude.quaternion() + d.dq * h;
    BodyState {
        position_ned_m: s.position_ned_m + d.dp * h,
        velocity_ned_mps: s.velocity_ned_mps + d.dv * h,
        attitude: UnitQuaternion::new_normalize(q),
        rate_body_radps: s.rate_body_radps + d.dw * h,
    }
}

/// One classical RK4 step of `dt_s`; `wrench(state)` gives the forces at each stage together
/// with whatever else the caller computes with them. Returns the new state and the extras of
/// the last stage (evaluated at the Euler-predicted end state, which is what sensors read).
pub fn rk4_step<T>(
    s: &BodyState,
    m: &MassProps,
    dt_s: f64,
    mut wrench: impl FnMut(&BodyState) -> (Wrench, T),
) -> (BodyState, T) {
    let k1 = deriv(s, m, &wrench(s).0);
    let s2 = advance(s, &k1, dt_s / 2.0);
    let k2 = deriv(&s2, m, &wrench(&s2).0);
    let s3 = advance(s, &k2, dt_s / 2.0);
    let k3 = deriv(&s3, m, &wrench(&s3).0);
    let s4 = advance(s, &k3, dt_s);
    let (w4, extra) = wrench(&s4);
    let k4 = deriv(&s4, m, &w4);
    let c = |a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>, d: Vector3<f64>| {
        (a + (b + c) * 2.0 + d) * (dt_s / 6.0)
    };
    let q = s.attitude.quaternion() + (k1.dq + (k2.dq + k3.dq) * 2.0 + k4.dq) * (dt_s / 6.0);
    let next = BodyState {
        position_ned_m: s.position_ned_m + c(k1.dp, k2.dp, k3.dp, k4.dp),
        velocity_ned_mps: s.velocity_ned_mps + c(k1.dv, k2.dv, k3.dv, k4.dv),
        attitude: UnitQuaternion::new_normalize(q),
        rate_body_radps: s.rate_body_radps + c(k1.dw, k2.dw, k3.dw, k4.dw),
    };
    (next, extra)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_fall_and_torque_free_spin_are_exact_enough() {
        let m = MassProps {
            mass_kg: 2.0,
            inertia: Matrix3::identity(),
            inertia_inv: Matrix3::identity(),
        };
        let mut s = BodyState::at_rest(Vector3::zeros(), 0.0);
        for _ in 0..1000 {
            s = rk4_step(&s, &m, 0.001, |_| (Wrench::default(), ())).0;
        }
        assert!((s.position_ned_m.z - 0.5 * GRAVITY_MSS).abs() < 1e-9);
        // Spin about z at 1 rad/s for π seconds turns yaw by π.
        let mut s = BodyState::at_rest(Vector3::zeros(), 0.0);
        s.rate_body_radps = Vector3::new(0.0, 0.0, 1.0);
        let n = 10_000;
        for _ in 0..n {
            let hold = Wrench {
                force_body_n: Vector3::new(0.0, 0.0, -2.0 * GRAVITY_MSS),
                ..Default::default()
            };
            s = rk4_step(&s, &m, std::f64::consts::PI / n as f64, |_| (hold, ())).0;
        }
        let (_, _, yaw) = s.attitude.euler_angles();
        assert!((yaw.abs() - std::f64::consts::PI).abs() < 1e-6, "{yaw}");
        assert!(s.position_ned_m.norm() < 1e-9);
    }
}
