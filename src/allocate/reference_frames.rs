//! Reference geometries for tests, benchmarks and the docs table, built per CONVENTIONS.md:
//! column i = max_thrust_i · [1, −y_i, x_i, yaw_dir_i · k_q_i], yaw_dir = +1 CCW, −1 CW.
//! Angles are ArduPilot's (degrees clockwise from the nose, libraries/AP_Motors/AP_MotorsMatrix.cpp
//! setup_motors), motor i+1 in column i. The flight code takes B from `model`, never from here.

use super::ActuationMatrix;

/// One rotor: bearing clockwise from the nose (deg), arm length (m), CCW or not.
#[derive(Clone, Copy, Debug)]
pub struct Rotor {
    pub angle_deg: f64,
    pub arm_m: f64,
    pub ccw: bool,
}

/// B0 for rotors with thrust axes along −z_body.
pub fn actuation(rotors: &[Rotor], max_thrust_n: f64, k_q_m: f64) -> ActuationMatrix {
    ActuationMatrix::from_fn(rotors.len(), |r, i| {
        let rotor = rotors[i];
        let (s, c) = rotor.angle_deg.to_radians().sin_cos();
        let (x, y) = (rotor.arm_m * c, rotor.arm_m * s);
        let yaw_dir = if rotor.ccw { 1.0 } else { -1.0 };
        max_thrust_n
            * match r {
                0 => 1.0,
                1 => -y,
                2 => x,
                _ => yaw_dir * k_q_m,
            }
    })
}

const fn rotor(angle_deg: f64, arm_m: f64, ccw: bool) -> Rotor {
    Rotor {
        angle_deg,
        arm_m,
        ccw,
    }
}

/// The paper's octocopter as the team assumes it: ArduPilot plus-octa numbering, motors 3–6
/// outboard at 0.785 m, 1, 2, 7, 8 inboard at 0.45 m, 30 N each, k_q = 0.016 m.
pub fn paper_octocopter() -> ActuationMatrix {
    let (o, n) = (0.785, 0.45);
    let rotors = [
        rotor(0.0, n, false),
        rotor(180.0, n, false),
        rotor(45.0, o, true),
        rotor(135.0, o, true),
        rotor(-45.0, o, true),
        rotor(-135.0, o, true),
        rotor(-90.0, n, false),
        rotor(90.0, n, false),
    ];
    actuation(&rotors, 30.0, 0.016)
}

/// ArduPilot quad-X (FRAME_CLASS 1, FRAME_TYPE 1), 0.25 m arms, 10 N motors.
pub fn quad_x() -> ActuationMatrix {
    let rotors = [
        rotor(45.0, 0.25, true),
        rotor(-135.0, 0.25, true),
        rotor(-45.0, 0.25, false),
        rotor(135.0, 0.25, false),
    ];
    actuation(&rotors, 10.0, 0.016)
}

/// ArduPilot hexa-X (FRAME_CLASS 2, FRAME_TYPE 1), 0.35 m arms, 15 N motors.
pub fn hexa_x() -> ActuationMatrix {
    let rotors = [
        rotor(90.0, 0.35, false),
        rotor(-90.0, 0.35, true),
        rotor(-30.0, 0.35, false),
        rotor(150.0, 0.35, true),
        rotor(30.0, 0.35, true),
        rotor(-150.0, 0.35, false),
    ];
    actuation(&rotors, 15.0, 0.016)
}

/// B0·diag(η).
pub fn with_effectiveness(b0: &ActuationMatrix, eta: &[f64]) -> ActuationMatrix {
    let mut b = b0.clone();
    for (i, e) in eta.iter().enumerate().take(b.ncols()) {
        b.column_mut(i).scale_mut(*e);
    }
    b
}
