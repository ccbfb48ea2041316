//! What the SITL-like endpoint needs from the vehicle behind it.
//!
//! The embedded simulator implements this; the endpoint never knows more about it. Keeping the
//! contract this small is what lets the same endpoint serve any vehicle file.

use nalgebra::{UnitQuaternion, Vector3};

/// ArduCopter's flight modes, with their `custom_mode` numbers (ArduCopter/mode.h).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CopterMode {
    Stabilize,
    AltHold,
    Guided,
    Loiter,
    Land,
}

impl CopterMode {
    pub fn custom_mode(self) -> u32 {
        match self {
            CopterMode::Stabilize => 0,
            CopterMode::AltHold => 2,
            CopterMode::Guided => 4,
            CopterMode::Loiter => 5,
            CopterMode::Land => 9,
        }
    }

    pub fn from_custom_mode(mode: u32) -> Option<CopterMode> {
        Some(match mode {
            0 => CopterMode::Stabilize,
            2 => CopterMode::AltHold,
            4 => CopterMode::Guided,
            5 => CopterMode::Loiter,
            9 => CopterMode::Land,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            CopterMode::Stabilize => "STABILIZE",
            CopterMode::AltHold => "ALT_HOLD",
            CopterMode::Guided => "GUIDED",
            CopterMode::Loiter => "LOITER",
            CopterMode::Land => "LAND",
        }
    }
}

/// A guided-mode set-point, as SET_POSITION_TARGET_LOCAL_NED carries it. Each part is optional,
/// as the message's type mask makes it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GuidedTarget {
    pub position_ned_m: Option<Vector3<f64>>,
    pub velocity_ned_mps: Option<Vector3<f64>>,
    pub accel_ned_mps2: Option<Vector3<f64>>,
    pub yaw_rad: Option<f64>,
    pub yaw_rate_radps: Option<f64>,
}

/// What the vehicle's sensors and outputs read now: the raw material of every telemetry message.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleSnapshot {
    pub time_us: u64,
    /// Specific force in the body frame (what an accelerometer reads), m/s².
    pub specific_force_body_mps2: Vector3<f64>,
    pub gyro_body_radps: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_mps: Vector3<f64>,
    /// PWM on each servo output, µs; index i is SERVO(i+1).
    pub servo_pwm_us: Vec<u16>,
    /// ESC telemetry rpm per motor, when the vehicle reports it.
    pub motor_rpm: Option<Vec<f64>>,
}

/// The vehicle side of the endpoint. Errors are the text ArduPilot would send as STATUSTEXT.
pub trait Autopilot {
    fn arm(&mut self) -> Result<(), String>;
    fn disarm(&mut self) -> Result<(), String>;
    fn armed(&self) -> bool;
    fn set_mode(&mut self, mode: CopterMode) -> Result<(), String>;
    fn mode(&self) -> CopterMode;
    /// MAV_CMD_DO_PARACHUTE PARACHUTE_RELEASE, as Copter::parachute_manual_release checks it:
    /// nothing without CHUTE_ENABLED, refused when landed or below CHUTE_ALT_MIN.
    fn release_parachute(&mut self) -> Result<(), String>;
    fn takeoff(&mut self, altitude_m: f64) -> Result<(), String>;
    fn guided_target(&mut self, target: GuidedTarget) -> Result<(), String>;
    fn snapshot(&self) -> VehicleSnapshot;
    /// The vehicle owns its parameter table (its scripts add to it, as ArduPilot's do); the
    /// endpoint only serves it. Indices are positions in a stable order.
    fn param_count(&self) -> usize;
    fn param_at(&self, index: usize) -> Option<(String, f32)>;
    fn param_index(&self, name: &str) -> Option<usize>;
    /// Sets an existing parameter and acts on it (SIM_ENGINE_*, MOT_*, ...). Returns false for
    /// an unknown name or a value it refuses, as ArduPilot ignores such a PARAM_SET.
    fn param_set(&mut self, name: &str, value: f32) -> bool;
}
