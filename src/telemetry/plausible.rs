//! Values no healthy flight controller sends: a sample carrying one is dropped (and counted by
//! the ingest), never given to the estimator. NaN and infinity are refused earlier, in
//! `decode.rs`; here are the finite values that are still impossible.
//!
//! The bounds are the sensors' and the mixer's own: wider than anything a vehicle flies, so a
//! real sample is never dropped, and narrow enough that garbage (a corrupted or forged frame
//! that passed the CRC) is.

use super::decode::{RawSample, SampleData};

/// The widest gyro full scale ArduPilot's IMU drivers configure (±4000 °/s, e.g. the
/// ICM-42688's), rad/s.
pub const MAX_RATE_RADPS: f64 = 4000.0 * std::f64::consts::PI / 180.0;
/// The widest accelerometer full scale of the IMUs ArduPilot supports (±40 g, ADIS1647x), m/s².
pub const MAX_SPECIFIC_FORCE_MPS2: f64 = 40.0 * 9.80665;
/// Far beyond any multirotor, m/s (LOCAL_POSITION_NED velocity).
pub const MAX_SPEED_MPS: f64 = 300.0;
/// How far outside MOT_PWM_MIN..MOT_PWM_MAX a motor output may read. ArduPilot's mixer never
/// leaves the range (AP_MotorsMulticopter::output_to_pwm clamps to it, and sends MOT_PWM_MIN
/// when disarmed); the margin only absorbs rounding and a log of a vehicle whose range was
/// changed slightly, µs.
pub const PWM_MARGIN_US: f32 = 50.0;

/// The motor outputs' range: the vehicle's MOT_PWM_MIN/MAX (checked against the vehicle file
/// by the pre-flight) and the servo outputs that drive motors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorPwmRange {
    pub min_us: f32,
    pub max_us: f32,
    /// Bit n set: SERVO(n+1) drives a motor. Other outputs (a gimbal, a gripper) may read
    /// anything.
    pub motor_outputs: u16,
}

impl MotorPwmRange {
    /// `servos`: 1-based servo output of each motor (`VehicleRequirements::motor_servos`).
    pub fn new(min_us: f32, max_us: f32, servos: &[u8]) -> Self {
        let motor_outputs = servos
            .iter()
            .filter(|s| (1..=16).contains(*s))
            .fold(0u16, |m, s| m | 1 << (s - 1));
        Self {
            min_us,
            max_us,
            motor_outputs,
        }
    }

    /// Whether `pwm_us` can be a motor output. 0 is: ArduPilot sends 0 for an output it does
    /// not drive (SRV_Channels: no function, or a disabled output), and the estimator reads it
    /// as "no command" anyway.
    pub fn allows(&self, pwm_us: u16) -> bool {
        let pwm = f32::from(pwm_us);
        pwm_us == 0 || (self.min_us - PWM_MARGIN_US..=self.max_us + PWM_MARGIN_US).contains(&pwm)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SampleLimits {
    /// `None`: the motor range is not known (a log read without a vehicle), outputs unchecked.
    pub motor_pwm: Option<MotorPwmRange>,
}

/// Why a sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Implausible {
    Rate,
    SpecificForce,
    Speed,
    /// SERVO(n) drives a motor and its PWM is outside MOT_PWM_MIN/MAX ± the margin.
    MotorPwm {
        servo: u8,
    },
}

pub fn check(sample: &RawSample, limits: &SampleLimits) -> Result<(), Implausible> {
    let within = |v: &nalgebra::Vector3<f64>, bound: f64| v.iter().all(|x| x.abs() <= bound);
    match &sample.data {
        SampleData::Imu(i) => {
            if !within(&i.gyro_body_radps, MAX_RATE_RADPS) {
                return Err(Implausible::Rate);
            }
            if !within(&i.specific_force_body_mps2, MAX_SPECIFIC_FORCE_MPS2) {
                return Err(Implausible::SpecificForce);
            }
        }
        SampleData::Attitude(a) if !within(&a.rate_body_radps, MAX_RATE_RADPS) => {
            return Err(Implausible::Rate)
        }
        SampleData::Position(p) if !within(&p.velocity_ned_mps, MAX_SPEED_MPS) => {
            return Err(Implausible::Speed)
        }
        // Port 0 is SERVO1..16, where the motors are; the estimator reads no other port.
        SampleData::Servo(s) if s.port == 0 => {
            if let Some(range) = &limits.motor_pwm {
                for (n, pwm) in s.pwm_us.iter().enumerate() {
                    if range.motor_outputs & (1 << n) != 0 && !range.allows(*pwm) {
                        return Err(Implausible::MotorPwm { servo: n as u8 + 1 });
                    }
                }
            }
        }
        _ => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::decode::{decode, ServoSample};
    use crate::telemetry::MessageTime;
    use mavlink::dialects::ardupilotmega::*;

    fn servo(pwm6: u16, port: u8) -> RawSample {
        let mut pwm_us = [1100u16; 16];
        pwm_us[5] = pwm6;
        pwm_us[12] = 2500; // a non-motor output: anything goes
        RawSample {
            time: MessageTime::None,
            data: SampleData::Servo(ServoSample { port, pwm_us }),
        }
    }

    #[test]
    fn motor_outputs_outside_the_range_are_refused_and_zero_is_off() {
        let limits = SampleLimits {
            motor_pwm: Some(MotorPwmRange::new(
                1000.0,
                2000.0,
                &[1, 2, 3, 4, 5, 6, 7, 8],
            )),
        };
        for ok in [0, 950, 1000, 1500, 2000, 2050] {
            assert_eq!(check(&servo(ok, 0), &limits), Ok(()), "{ok}");
        }
        for bad in [1, 949, 2051, 3000, u16::MAX] {
            assert_eq!(
                check(&servo(bad, 0), &limits),
                Err(Implausible::MotorPwm { servo: 6 }),
                "{bad}"
            );
        }
        // Another port, or no range known: not checked.
        assert_eq!(check(&servo(3000, 1), &limits), Ok(()));
        assert_eq!(check(&servo(3000, 0), &SampleLimits::default()), Ok(()));
    }

    #[test]
    fn imu_and_attitude_beyond_the_sensors_are_refused() {
        let limits = SampleLimits::default();
        let imu = |gyro: f32, acc: f32| {
            decode(&MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                xgyro: gyro,
                zacc: acc,
                ..HIGHRES_IMU_DATA::DEFAULT
            }))
            .unwrap()
        };
        assert_eq!(check(&imu(10.0, -9.8), &limits), Ok(()));
        assert_eq!(check(&imu(80.0, -9.8), &limits), Err(Implausible::Rate));
        assert_eq!(
            check(&imu(0.0, -1e6), &limits),
            Err(Implausible::SpecificForce)
        );
        let att = decode(&MavMessage::ATTITUDE(ATTITUDE_DATA {
            yawspeed: -1e9,
            ..ATTITUDE_DATA::DEFAULT
        }))
        .unwrap();
        assert_eq!(check(&att, &limits), Err(Implausible::Rate));
    }
}
