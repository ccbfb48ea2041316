//! Telemetry: MavMessage → time-stamped samples on the vehicle's clock, the stream requests
//! that make ArduPilot send them, and the watch on streams that go stale or missing.

pub mod clock;
pub mod decode;
pub mod ingest;
pub mod plausible;
pub mod rate;
pub mod request;
pub mod streams;
pub mod task;

pub use clock::VehicleClock;
pub use decode::{
    decode, AttitudeSample, EscSample, HeartbeatSample, ImuSample, ImuSource, MessageTime,
    PositionSample, RawSample, SampleData, ServoSample,
};
pub use ingest::{IngestCounters, Sample, TelemetryIngest};
pub use plausible::{MotorPwmRange, SampleLimits};
pub use rate::{RateMonitor, SlowStream};
pub use request::{request_streams, RequestError, RequestTarget, StreamGrant};
pub use streams::{interval_us, Stream, StreamHealth, StreamMonitor, StreamProblem, ALL_STREAMS};
pub use task::{spawn_telemetry, TelemetryConfig, TelemetryHealth};
