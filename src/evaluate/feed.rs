//! The simulated vehicle's telemetry as the bridge receives it: `telemetry::Sample`s at
//! ArduCopter-like stream rates (what `telemetry::request_streams` asks a real autopilot for),
//! built from the simulator's sensors instead of decoded from MAVLink.

use crate::model::MAX_MOTORS;
use crate::sim::SimVehicle;
use crate::telemetry::{
    AttitudeSample, EscSample, HeartbeatSample, ImuSample, ImuSource, PositionSample, Sample,
    SampleData, ServoSample,
};

/// ArduCopter's GUIDED custom mode, as HEARTBEAT reports it.
const GUIDED_MODE: u32 = 4;

/// Stream rates, Hz. The defaults are what a Cube Orange+ sends the bridge (docs/bridge.md):
/// HIGHRES_IMU 400, ATTITUDE and SERVO_OUTPUT_RAW 100, LOCAL_POSITION_NED 50, ESC_TELEMETRY
/// 50, HEARTBEAT 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TelemetryRates {
    pub imu_hz: f64,
    pub attitude_hz: f64,
    pub servo_hz: f64,
    pub position_hz: f64,
    pub esc_hz: f64,
    pub heartbeat_hz: f64,
}

impl Default for TelemetryRates {
    fn default() -> Self {
        TelemetryRates {
            imu_hz: 400.0,
            attitude_hz: 100.0,
            servo_hz: 100.0,
            position_hz: 50.0,
            esc_hz: 50.0,
            heartbeat_hz: 1.0,
        }
    }
}

/// When each stream is next due, in simulated µs.
#[derive(Clone, Debug)]
pub struct TelemetryFeed {
    period_us: [u64; 6],
    next_us: [u64; 6],
}

impl TelemetryFeed {
    pub fn new(rates: &TelemetryRates) -> Self {
        let hz = [
            rates.heartbeat_hz,
            rates.position_hz,
            rates.attitude_hz,
            rates.servo_hz,
            rates.esc_hz,
            rates.imu_hz,
        ];
        TelemetryFeed {
            period_us: hz.map(|h| (1e6 / h.max(0.1)).round() as u64),
            next_us: [0; 6],
        }
    }

    /// The samples due at the vehicle's present time, in the order a flight controller sends
    /// them within one loop (the IMU last, so an estimate sees the freshest of the others).
    /// ESC telemetry only when the simulator reports rpm.
    pub fn due(&mut self, sim: &SimVehicle, out: &mut Vec<Sample>) {
        let t = sim.time_us();
        let tel = sim.telemetry();
        for k in 0..6 {
            if t < self.next_us[k] {
                continue;
            }
            // Keep the cadence even when a step overshoots the due time.
            self.next_us[k] =
                self.next_us[k].max(t.saturating_sub(self.period_us[k])) + self.period_us[k];
            let sample = |data| Sample {
                time_boot_us: t,
                host_time_us: t,
                data,
            };
            match k {
                0 => out.push(sample(SampleData::Heartbeat(HeartbeatSample {
                    armed: sim.armed(),
                    custom_mode: GUIDED_MODE,
                }))),
                1 => out.push(sample(SampleData::Position(PositionSample {
                    position_ned_m: tel.position_ned_m,
                    velocity_ned_mps: tel.velocity_ned_mps,
                }))),
                2 => out.push(sample(SampleData::Attitude(AttitudeSample {
                    attitude: tel.attitude,
                    rate_body_radps: tel.gyro_body_radps,
                }))),
                3 => {
                    let mut pwm_us = [0u16; 16];
                    for (p, &v) in pwm_us.iter_mut().zip(&tel.pwm_us[..tel.motor_count]) {
                        *p = v.round().clamp(0.0, f64::from(u16::MAX)) as u16;
                    }
                    out.push(sample(SampleData::Servo(ServoSample { port: 0, pwm_us })));
                }
                4 => {
                    let Some(rpm) = tel.rpm else { continue };
                    // ESC_TELEMETRY_1_TO_4, 5_TO_8, ...: four motors a message.
                    for first in (0..tel.motor_count.min(MAX_MOTORS)).step_by(4) {
                        let mut r = [0.0; 4];
                        for (j, slot) in r.iter_mut().enumerate() {
                            *slot = rpm.get(first + j).copied().unwrap_or(0.0);
                        }
                        out.push(sample(SampleData::Esc(EscSample {
                            first_motor: first as u8,
                            rpm: r,
                        })));
                    }
                }
                _ => out.push(sample(SampleData::Imu(ImuSample {
                    specific_force_body_mps2: tel.specific_force_body_mps2,
                    gyro_body_radps: tel.gyro_body_radps,
                    source: ImuSource::Highres,
                }))),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::EvalSetup;
    use crate::sim::{SimConfig, SimVehicleConfig};

    fn counts(rpm: bool) -> [usize; 6] {
        let vehicle = EvalSetup::shipped().unwrap().vehicle;
        let mut sim = SimVehicle::new(
            vehicle,
            SimVehicleConfig {
                sim: SimConfig {
                    esc_rpm_per_command: if rpm { 15_000.0 } else { 0.0 },
                    ..SimConfig::default()
                },
                ..SimVehicleConfig::default()
            },
        );
        let mut feed = TelemetryFeed::new(&TelemetryRates::default());
        let mut out = Vec::new();
        let mut n = [0; 6];
        for _ in 0..1200 * 2 {
            sim.step();
            out.clear();
            feed.due(&sim, &mut out);
            for s in &out {
                let k = match s.data {
                    SampleData::Heartbeat(_) => 0,
                    SampleData::Position(_) => 1,
                    SampleData::Attitude(_) => 2,
                    SampleData::Servo(_) => 3,
                    SampleData::Esc(_) => 4,
                    SampleData::Imu(_) => 5,
                };
                assert_eq!(s.time_boot_us, sim.time_us());
                n[k] += 1;
            }
        }
        n
    }

    #[test]
    fn two_seconds_of_telemetry_at_the_stream_rates() {
        // Heartbeat 1 Hz, position 50, attitude 100, servo 100, ESC 2 × 50 (two messages for
        // eight motors), IMU 400; one due time more or less for where the window falls.
        let want = [2, 100, 200, 200, 200, 800];
        let per_due = [1, 1, 1, 1, 2, 1];
        let got = counts(true);
        for k in 0..6 {
            assert!(
                got[k].abs_diff(want[k]) <= per_due[k],
                "{got:?} vs {want:?}"
            );
        }
        assert_eq!(counts(false)[4], 0, "no ESC telemetry without rpm");
    }
}
