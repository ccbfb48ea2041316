//! The telemetry streams the bridge needs, the message ids that can serve each, and the
//! staleness monitor that says which stream is late or missing.

use mavlink::dialects::ardupilotmega::*;
use mavlink::MessageData;

/// ArduPilot refuses message intervals below 3 ms (GCS_Common.cpp; seen on SITL: 400 Hz is
/// refused, 333 Hz served).
pub const MIN_INTERVAL_US: u32 = 3_000;
pub const MAX_RATE_HZ: f64 = 1e6 / MIN_INTERVAL_US as f64;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StreamError {
    #[error("telemetry rate {rate_hz} Hz: expected a rate in (0, {max:.1}] Hz (ArduPilot's 3 ms interval floor)", max = MAX_RATE_HZ)]
    BadRate { rate_hz: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stream {
    Imu,
    Attitude,
    LocalPosition,
    ServoOutput,
    /// ESC_TELEMETRY_1_TO_4; its 5_TO_8 sibling comes with it (ArduPilot refuses to stream
    /// 5_TO_8 on its own).
    EscTelemetry,
}

pub const ALL_STREAMS: [Stream; 5] = [
    Stream::Imu,
    Stream::Attitude,
    Stream::LocalPosition,
    Stream::ServoOutput,
    Stream::EscTelemetry,
];

impl Stream {
    pub fn name(self) -> &'static str {
        match self {
            Stream::Imu => "IMU (HIGHRES_IMU/RAW_IMU/SCALED_IMU)",
            Stream::Attitude => "ATTITUDE_QUATERNION/ATTITUDE",
            Stream::LocalPosition => "LOCAL_POSITION_NED",
            Stream::ServoOutput => "SERVO_OUTPUT_RAW",
            Stream::EscTelemetry => "ESC_TELEMETRY_1_TO_4",
        }
    }

    /// Message ids to request, best first: a refusal moves on to the next one.
    pub fn request_candidates(self) -> &'static [u32] {
        match self {
            Stream::Imu => &[HIGHRES_IMU_DATA::ID, RAW_IMU_DATA::ID, SCALED_IMU_DATA::ID],
            Stream::Attitude => &[ATTITUDE_QUATERNION_DATA::ID, ATTITUDE_DATA::ID],
            Stream::LocalPosition => &[LOCAL_POSITION_NED_DATA::ID],
            Stream::ServoOutput => &[SERVO_OUTPUT_RAW_DATA::ID],
            Stream::EscTelemetry => &[ESC_TELEMETRY_1_TO_4_DATA::ID],
        }
    }

    /// The stream a message feeds, if any.
    pub fn of_message(message_id: u32) -> Option<Stream> {
        match message_id {
            HIGHRES_IMU_DATA::ID | RAW_IMU_DATA::ID | SCALED_IMU_DATA::ID => Some(Stream::Imu),
            ATTITUDE_QUATERNION_DATA::ID | ATTITUDE_DATA::ID => Some(Stream::Attitude),
            LOCAL_POSITION_NED_DATA::ID => Some(Stream::LocalPosition),
            SERVO_OUTPUT_RAW_DATA::ID => Some(Stream::ServoOutput),
            ESC_TELEMETRY_1_TO_4_DATA::ID | ESC_TELEMETRY_5_TO_8_DATA::ID => {
                Some(Stream::EscTelemetry)
            }
            _ => None,
        }
    }
}

/// Interval to request for `rate_hz`; refuses rates ArduPilot would refuse.
pub fn interval_us(rate_hz: f64) -> Result<u32, StreamError> {
    // A hair of slack so "333" (3003 µs) and "333.33" are both accepted.
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= MAX_RATE_HZ + 0.01) {
        return Err(StreamError::BadRate { rate_hz });
    }
    Ok(((1e6 / rate_hz).round() as u32).max(MIN_INTERVAL_US))
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StreamHealth {
    Fresh,
    /// Seen, but not for `age_ms`.
    Stale {
        age_ms: f64,
    },
    /// Not seen at all since monitoring began, `waited_ms` ago.
    Missing {
        waited_ms: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamProblem {
    pub stream: Stream,
    pub health: StreamHealth,
}

impl std::fmt::Display for StreamProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.health {
            StreamHealth::Fresh => write!(f, "{}: fresh", self.stream.name()),
            StreamHealth::Stale { age_ms } => {
                write!(
                    f,
                    "{}: stale, last seen {age_ms:.0} ms ago",
                    self.stream.name()
                )
            }
            StreamHealth::Missing { waited_ms } => write!(
                f,
                "{}: missing, nothing in {waited_ms:.0} ms",
                self.stream.name()
            ),
        }
    }
}

/// Watches host arrival times of each expected stream. Host time, not vehicle time: a
/// vehicle clock stops advancing exactly when its messages stop arriving.
#[derive(Debug, Clone)]
pub struct StreamMonitor {
    expected: Vec<Stream>,
    last_seen_us: [Option<u64>; ALL_STREAMS.len()],
    started_us: u64,
    stale_after_us: u64,
}

impl StreamMonitor {
    /// `stale_after_us`: how long a stream may go quiet before it is called stale (and, from
    /// `started_us`, before a never-seen one is called missing).
    pub fn new(expected: &[Stream], started_us: u64, stale_after_us: u64) -> Self {
        Self {
            expected: expected.to_vec(),
            last_seen_us: [None; ALL_STREAMS.len()],
            started_us,
            stale_after_us,
        }
    }

    /// Starts the missing-stream clock again (after a reconnect, or a new stream request).
    pub fn restart(&mut self, now_us: u64) {
        self.started_us = now_us;
        self.last_seen_us = [None; ALL_STREAMS.len()];
    }

    pub fn observe(&mut self, message_id: u32, host_time_us: u64) {
        if let Some(s) = Stream::of_message(message_id) {
            self.last_seen_us[s as usize] = Some(host_time_us);
        }
    }

    pub fn health(&self, stream: Stream, now_us: u64) -> StreamHealth {
        match self.last_seen_us[stream as usize] {
            Some(t) if now_us.saturating_sub(t) <= self.stale_after_us => StreamHealth::Fresh,
            Some(t) => StreamHealth::Stale {
                age_ms: now_us.saturating_sub(t) as f64 / 1e3,
            },
            None if now_us.saturating_sub(self.started_us) <= self.stale_after_us => {
                StreamHealth::Fresh
            }
            None => StreamHealth::Missing {
                waited_ms: now_us.saturating_sub(self.started_us) as f64 / 1e3,
            },
        }
    }

    /// The expected streams that are stale or missing at `now_us`, in a fixed order.
    pub fn problems(&self, now_us: u64) -> impl Iterator<Item = StreamProblem> + '_ {
        self.expected.iter().filter_map(move |&stream| {
            let health = self.health(stream, now_us);
            (health != StreamHealth::Fresh).then_some(StreamProblem { stream, health })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_follow_ardupilots_floor() {
        assert_eq!(interval_us(333.0), Ok(3003));
        assert_eq!(interval_us(200.0), Ok(5000));
        assert!(interval_us(400.0).is_err());
        assert!(interval_us(0.0).is_err());
        assert!(interval_us(f64::NAN).is_err());
        let e = interval_us(400.0).unwrap_err().to_string();
        assert!(e.contains("400") && e.contains("3 ms"), "{e}");
    }

    #[test]
    fn monitor_names_stale_and_missing_streams() {
        let mut m = StreamMonitor::new(&ALL_STREAMS, 0, 500_000);
        assert_eq!(m.problems(100_000).count(), 0);
        m.observe(HIGHRES_IMU_DATA::ID, 600_000);
        m.observe(ATTITUDE_QUATERNION_DATA::ID, 600_000);
        m.observe(SERVO_OUTPUT_RAW_DATA::ID, 600_000);
        m.observe(ESC_TELEMETRY_5_TO_8_DATA::ID, 600_000);
        m.observe(HIGHRES_IMU_DATA::ID, 1_500_000);
        m.observe(ATTITUDE_QUATERNION_DATA::ID, 1_500_000);
        m.observe(SERVO_OUTPUT_RAW_DATA::ID, 1_500_000);
        let p: Vec<String> = m.problems(1_600_000).map(|p| p.to_string()).collect();
        assert_eq!(
            p,
            [
                "LOCAL_POSITION_NED: missing, nothing in 1600 ms",
                "ESC_TELEMETRY_1_TO_4: stale, last seen 1000 ms ago"
            ]
        );
    }
}
