//! Time-stamped inputs of the estimator, one type per telemetry stream.
//!
//! Streams arrive at different rates (ArduCopter streams each MAVLink message at its own
//! interval), so each sample carries its own time. IMU samples drive the update; the others
//! are held until they go stale (see `residual.rs`).

use nalgebra::{UnitQuaternion, Vector3};

use crate::model::MAX_MOTORS;

/// Accelerometer and gyro, body frame FRD.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    pub time_us: u64,
    /// Specific force (what an accelerometer reads: non-gravitational acceleration), m/s².
    pub specific_force_mps2: Vector3<f64>,
    pub gyro_rps: Vector3<f64>,
}

/// Attitude, body → NED.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeSample {
    pub time_us: u64,
    pub body_to_ned: UnitQuaternion<f64>,
}

/// Velocity over ground, NED.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VelocitySample {
    pub time_us: u64,
    pub velocity_ned_mps: Vector3<f64>,
}

/// What the flight controller commanded each motor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MotorOutputs {
    /// Servo outputs in µs (SERVO_OUTPUT_RAW); converted through the vehicle's MOT_* chain.
    PwmUs([u16; MAX_MOTORS]),
    /// Normalised thrust command u ∈ [0,1] (after ArduPilot's thrust linearisation).
    ThrustFraction([f64; MAX_MOTORS]),
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorSample {
    pub time_us: u64,
    /// Entries past the vehicle's motor count are ignored.
    pub outputs: MotorOutputs,
}

/// ESC telemetry (DShot / BLHeli), rpm per motor. A motor whose ESC did not report is `NaN`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RpmSample {
    pub time_us: u64,
    pub rpm: [f64; MAX_MOTORS],
}

/// One input of any stream.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sample {
    Imu(ImuSample),
    Attitude(AttitudeSample),
    Velocity(VelocitySample),
    Motors(MotorSample),
    Rpm(RpmSample),
    /// The composite tracking error s of eq. 26 (NED, m/s), from the position controller.
    /// Optional: without it the adaptation is the pure Kalman-filter form.
    TrackingError {
        time_us: u64,
        s_ned: Vector3<f64>,
    },
}

impl Sample {
    pub fn time_us(&self) -> u64 {
        match self {
            Sample::Imu(s) => s.time_us,
            Sample::Attitude(s) => s.time_us,
            Sample::Velocity(s) => s.time_us,
            Sample::Motors(s) => s.time_us,
            Sample::Rpm(s) => s.time_us,
            Sample::TrackingError { time_us, .. } => *time_us,
        }
    }
}
