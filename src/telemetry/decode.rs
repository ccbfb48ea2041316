//! MavMessage → plain samples in SI units, body FRD / world NED, on the vehicle's clock.
//! Synchronous and I/O-free: the live link and `nfft replay` (tlog → samples) both call it.

use mavlink::dialects::ardupilotmega::MavMessage;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// ArduPilot's GRAVITY_MSS; RAW_IMU / SCALED_IMU carry acceleration in milli-g
/// (GCS_Common.cpp: `accel.x * 1000.0f / GRAVITY_MSS`).
const GRAVITY_MSS: f64 = 9.80665;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImuSource {
    Highres,
    Raw,
    Scaled,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Specific force (what an accelerometer reads): about (0, 0, −9.81) at rest, level.
    pub specific_force_body_mps2: Vector3<f64>,
    pub gyro_body_radps: Vector3<f64>,
    pub source: ImuSource,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSample {
    /// Body (FRD) → NED.
    pub attitude: UnitQuaternion<f64>,
    pub rate_body_radps: Vector3<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionSample {
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_mps: Vector3<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoSample {
    /// ArduPilot output port: 0 = SERVO1..16, 1 = SERVO17..32.
    pub port: u8,
    /// `pwm_us[i]` is SERVO(16·port + i + 1); 0 means the output is not sent.
    pub pwm_us: [u16; 16],
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EscSample {
    /// Index of the first of the four motors (0 for 1_TO_4, 4 for 5_TO_8, ...): motor
    /// `first_motor + k` is ArduPilot's motor `first_motor + k + 1`.
    pub first_motor: u8,
    /// ArduPilot sends mechanical rpm in the field named "eRPM" (AP_ESC_Telem).
    pub rpm: [f64; 4],
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeartbeatSample {
    pub armed: bool,
    pub custom_mode: u32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SampleData {
    Imu(ImuSample),
    Attitude(AttitudeSample),
    Position(PositionSample),
    Servo(ServoSample),
    Esc(EscSample),
    Heartbeat(HeartbeatSample),
}

/// What one message carries, with the vehicle timestamp it brings (`None` for messages that
/// have none, such as ESC_TELEMETRY and HEARTBEAT), as it came on the wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawSample {
    pub time: MessageTime,
    pub data: SampleData,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MessageTime {
    /// A 64-bit µs timestamp since boot.
    BootUs(u64),
    /// A 32-bit µs timestamp since boot (SERVO_OUTPUT_RAW): wraps every 71.6 minutes.
    BootUs32(u32),
    /// A 32-bit ms timestamp since boot.
    BootMs(u32),
    None,
}

fn v3(x: f32, y: f32, z: f32) -> Vector3<f64> {
    Vector3::new(x.into(), y.into(), z.into())
}

fn all_finite(values: &[f32]) -> bool {
    values.iter().all(|v| v.is_finite())
}

/// Decodes the messages telemetry uses; everything else (and any message carrying NaN or
/// infinity) gives `None`, so bad numbers never reach the estimator.
pub fn decode(message: &MavMessage) -> Option<RawSample> {
    let (time, data) = match message {
        MavMessage::HIGHRES_IMU(m) => {
            if !all_finite(&[m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro]) {
                return None;
            }
            (
                MessageTime::BootUs(m.time_usec),
                SampleData::Imu(ImuSample {
                    specific_force_body_mps2: v3(m.xacc, m.yacc, m.zacc),
                    gyro_body_radps: v3(m.xgyro, m.ygyro, m.zgyro),
                    source: ImuSource::Highres,
                }),
            )
        }
        MavMessage::RAW_IMU(m) => (
            MessageTime::BootUs(m.time_usec),
            SampleData::Imu(milli_units(
                [m.xacc, m.yacc, m.zacc],
                [m.xgyro, m.ygyro, m.zgyro],
                ImuSource::Raw,
            )),
        ),
        MavMessage::SCALED_IMU(m) => (
            MessageTime::BootMs(m.time_boot_ms),
            SampleData::Imu(milli_units(
                [m.xacc, m.yacc, m.zacc],
                [m.xgyro, m.ygyro, m.zgyro],
                ImuSource::Scaled,
            )),
        ),
        MavMessage::ATTITUDE_QUATERNION(m) => {
            if !all_finite(&[
                m.q1,
                m.q2,
                m.q3,
                m.q4,
                m.rollspeed,
                m.pitchspeed,
                m.yawspeed,
            ]) {
                return None;
            }
            let q: Quaternion<f64> =
                Quaternion::new(m.q1.into(), m.q2.into(), m.q3.into(), m.q4.into());
            // ArduPilot sends unit quaternions; a zero one (an uninitialised EKF) or one far from
            // unit length (corrupt, or overflowing when squared) has no attitude to give.
            if !((q.norm() - 1.0).abs() <= 0.1) {
                return None;
            }
            (
                MessageTime::BootMs(m.time_boot_ms),
                SampleData::Attitude(AttitudeSample {
                    attitude: UnitQuaternion::from_quaternion(q),
                    rate_body_radps: v3(m.rollspeed, m.pitchspeed, m.yawspeed),
                }),
            )
        }
        MavMessage::ATTITUDE(m) => {
            if !all_finite(&[
                m.roll,
                m.pitch,
                m.yaw,
                m.rollspeed,
                m.pitchspeed,
                m.yawspeed,
            ]) || !euler_in_range(m.roll, m.pitch, m.yaw)
            {
                return None;
            }
            (
                MessageTime::BootMs(m.time_boot_ms),
                SampleData::Attitude(AttitudeSample {
                    // nalgebra's from_euler_angles is Rz(yaw)·Ry(pitch)·Rx(roll): body→NED
                    // for aerospace (3-2-1) Euler angles, as ArduPilot reports them.
                    attitude: UnitQuaternion::from_euler_angles(
                        m.roll.into(),
                        m.pitch.into(),
                        m.yaw.into(),
                    ),
                    rate_body_radps: v3(m.rollspeed, m.pitchspeed, m.yawspeed),
                }),
            )
        }
        MavMessage::LOCAL_POSITION_NED(m) => {
            if !all_finite(&[m.x, m.y, m.z, m.vx, m.vy, m.vz]) {
                return None;
            }
            (
                MessageTime::BootMs(m.time_boot_ms),
                SampleData::Position(PositionSample {
                    position_ned_m: v3(m.x, m.y, m.z),
                    velocity_ned_mps: v3(m.vx, m.vy, m.vz),
                }),
            )
        }
        MavMessage::SERVO_OUTPUT_RAW(m) => (
            MessageTime::BootUs32(m.time_usec),
            SampleData::Servo(ServoSample {
                port: m.port,
                pwm_us: [
                    m.servo1_raw,
                    m.servo2_raw,
                    m.servo3_raw,
                    m.servo4_raw,
                    m.servo5_raw,
                    m.servo6_raw,
                    m.servo7_raw,
                    m.servo8_raw,
                    m.servo9_raw,
                    m.servo10_raw,
                    m.servo11_raw,
                    m.servo12_raw,
                    m.servo13_raw,
                    m.servo14_raw,
                    m.servo15_raw,
                    m.servo16_raw,
                ],
            }),
        ),
        MavMessage::ESC_TELEMETRY_1_TO_4(m) => (MessageTime::None, esc(0, &m.rpm)),
        MavMessage::ESC_TELEMETRY_5_TO_8(m) => (MessageTime::None, esc(4, &m.rpm)),
        MavMessage::ESC_TELEMETRY_9_TO_12(m) => (MessageTime::None, esc(8, &m.rpm)),
        MavMessage::HEARTBEAT(m) => (
            MessageTime::None,
            SampleData::Heartbeat(HeartbeatSample {
                armed: m.base_mode.contains(
                    mavlink::dialects::ardupilotmega::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
                ),
                custom_mode: m.custom_mode,
            }),
        ),
        _ => return None,
    };
    Some(RawSample { time, data })
}

/// ArduPilot reports roll and yaw in −π..π and pitch in −π/2..π/2 (AP_AHRS's Euler angles,
/// GCS_MAVLINK::send_attitude); a yaw in 0..2π, as other autopilots send, is allowed too. An
/// angle outside is no attitude at all (nalgebra would wrap it into a plausible one).
fn euler_in_range(roll: f32, pitch: f32, yaw: f32) -> bool {
    use std::f32::consts::{FRAC_PI_2, PI};
    // A few µrad of slack for the float rounding of ±π.
    const SLACK: f32 = 1e-3;
    roll.abs() <= PI + SLACK
        && pitch.abs() <= FRAC_PI_2 + SLACK
        && (-PI - SLACK..=2.0 * PI + SLACK).contains(&yaw)
}

fn milli_units(acc_mg: [i16; 3], gyro_mradps: [i16; 3], source: ImuSource) -> ImuSample {
    let a = |v: i16| f64::from(v) * GRAVITY_MSS / 1000.0;
    let g = |v: i16| f64::from(v) / 1000.0;
    ImuSample {
        specific_force_body_mps2: Vector3::new(a(acc_mg[0]), a(acc_mg[1]), a(acc_mg[2])),
        gyro_body_radps: Vector3::new(g(gyro_mradps[0]), g(gyro_mradps[1]), g(gyro_mradps[2])),
        source,
    }
}

fn esc(first_motor: u8, rpm: &[u16; 4]) -> SampleData {
    SampleData::Esc(EscSample {
        first_motor,
        rpm: rpm.map(f64::from),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::*;

    /// Random payloads of every telemetry message (NaN, infinities, zero quaternions included):
    /// what decodes is finite, nothing panics.
    #[test]
    fn random_payloads_decode_to_finite_samples_or_nothing() {
        use mavlink::{MavlinkVersion, Message, MessageData};
        let ids = [
            HIGHRES_IMU_DATA::ID,
            RAW_IMU_DATA::ID,
            SCALED_IMU_DATA::ID,
            ATTITUDE_DATA::ID,
            ATTITUDE_QUATERNION_DATA::ID,
            LOCAL_POSITION_NED_DATA::ID,
            SERVO_OUTPUT_RAW_DATA::ID,
            ESC_TELEMETRY_1_TO_4_DATA::ID,
        ];
        let mut state = 0x2545_F491_u32;
        let (mut some, mut none) = (0, 0);
        for n in 0..20_000usize {
            let mut payload = [0u8; 64];
            for b in payload.iter_mut() {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                *b = state as u8;
            }
            let Ok(m) = MavMessage::parse(MavlinkVersion::V2, ids[n % ids.len()], &payload) else {
                continue;
            };
            match decode(&m) {
                Some(s) => {
                    some += 1;
                    let finite = match s.data {
                        SampleData::Imu(i) => {
                            i.specific_force_body_mps2.iter().all(|v| v.is_finite())
                                && i.gyro_body_radps.iter().all(|v| v.is_finite())
                        }
                        SampleData::Attitude(a) => {
                            (a.attitude.norm() - 1.0).abs() < 1e-9
                                && a.attitude.coords.iter().all(|v| v.is_finite())
                                && a.rate_body_radps.iter().all(|v| v.is_finite())
                        }
                        SampleData::Position(p) => p
                            .position_ned_m
                            .iter()
                            .chain(p.velocity_ned_mps.iter())
                            .all(|v| v.is_finite()),
                        _ => true,
                    };
                    assert!(finite, "{m:?} → {s:?}");
                }
                None => none += 1,
            }
        }
        assert!(some > 1000 && none > 100, "{some} decoded, {none} refused");
    }

    #[test]
    fn raw_imu_milli_units_become_si() {
        let m = MavMessage::RAW_IMU(RAW_IMU_DATA {
            time_usec: 5,
            xacc: 0,
            yacc: 0,
            zacc: -1000,
            xgyro: 1000,
            ..RAW_IMU_DATA::DEFAULT
        });
        let s = decode(&m).unwrap();
        assert_eq!(s.time, MessageTime::BootUs(5));
        let SampleData::Imu(imu) = s.data else {
            panic!("not an IMU sample")
        };
        assert!((imu.specific_force_body_mps2.z + 9.80665).abs() < 1e-12);
        assert!((imu.gyro_body_radps.x - 1.0).abs() < 1e-12);
    }

    #[test]
    fn euler_and_quaternion_agree_and_nan_is_dropped() {
        let (roll, pitch, yaw) = (0.1f32, -0.2f32, 1.0f32);
        let q = UnitQuaternion::from_euler_angles(roll as f64, pitch as f64, yaw as f64);
        let from_q = decode(&MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            q1: q.w as f32,
            q2: q.i as f32,
            q3: q.j as f32,
            q4: q.k as f32,
            ..ATTITUDE_QUATERNION_DATA::DEFAULT
        }))
        .unwrap();
        let from_e = decode(&MavMessage::ATTITUDE(ATTITUDE_DATA {
            roll,
            pitch,
            yaw,
            ..ATTITUDE_DATA::DEFAULT
        }))
        .unwrap();
        let (SampleData::Attitude(a), SampleData::Attitude(b)) = (from_q.data, from_e.data) else {
            panic!("not attitude samples")
        };
        assert!(a.attitude.angle_to(&b.attitude) < 1e-6);
        // Nose 1 rad right of north: body x points north-east-ish.
        let x_ned = b.attitude * Vector3::x();
        assert!(x_ned.y > 0.8 && x_ned.x > 0.5);
        assert!(decode(&MavMessage::ATTITUDE(ATTITUDE_DATA {
            roll: f32::NAN,
            ..ATTITUDE_DATA::DEFAULT
        }))
        .is_none());
        for (roll, pitch, yaw) in [
            (4.0, 0.0, 0.0),
            (0.0, 1.6, 0.0),
            (0.0, 0.0, -3.2),
            (0.0, 0.0, 6.4),
        ] {
            assert!(
                decode(&MavMessage::ATTITUDE(ATTITUDE_DATA {
                    roll,
                    pitch,
                    yaw,
                    ..ATTITUDE_DATA::DEFAULT
                }))
                .is_none(),
                "{roll} {pitch} {yaw}"
            );
        }
        assert!(decode(&MavMessage::ATTITUDE(ATTITUDE_DATA {
            // ±π, π/2 and 2π as f32 rounds them: on the edge, inside.
            roll: -std::f32::consts::PI,
            pitch: std::f32::consts::FRAC_PI_2,
            yaw: std::f32::consts::TAU,
            ..ATTITUDE_DATA::DEFAULT
        }))
        .is_some());
    }
}
