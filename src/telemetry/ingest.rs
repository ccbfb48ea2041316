//! One step of the telemetry pipeline: a received message in, a sample on the vehicle's
//! clock out, and the stream monitor told. The live task and `nfft replay` both drive this.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::Message;

use super::clock::VehicleClock;
use super::decode::{decode, SampleData};
use super::plausible::{self, SampleLimits};
use super::streams::{Stream, StreamMonitor};

/// A decoded sample, stamped on the vehicle's clock (µs since the flight controller booted).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub time_boot_us: u64,
    /// When it arrived on the host (µs since the Unix epoch, as the .tlog stamps it).
    pub host_time_us: u64,
    pub data: SampleData,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IngestCounters {
    pub samples: u64,
    /// Messages telemetry does not use (PARAM_VALUE, STATUSTEXT, ...).
    pub not_telemetry: u64,
    /// Telemetry messages rejected for NaN/infinite or impossible values (`plausible.rs`:
    /// beyond the sensors' range, a motor output outside MOT_PWM_MIN/MAX).
    pub rejected_values: u64,
    /// Untimed messages (ESC_TELEMETRY) before any timed one set the clock.
    pub before_clock: u64,
}

impl IngestCounters {
    /// Both counts together (the sessions of one bridge run, each with its own ingest).
    pub fn plus(&self, other: &IngestCounters) -> IngestCounters {
        IngestCounters {
            samples: self.samples + other.samples,
            not_telemetry: self.not_telemetry + other.not_telemetry,
            rejected_values: self.rejected_values + other.rejected_values,
            before_clock: self.before_clock + other.before_clock,
        }
    }
}

pub struct TelemetryIngest {
    clock: VehicleClock,
    monitor: StreamMonitor,
    counters: IngestCounters,
    limits: SampleLimits,
}

impl TelemetryIngest {
    /// Checks only what needs no vehicle: finite values within the sensors' range.
    pub fn new(monitor: StreamMonitor) -> Self {
        Self::with_limits(monitor, SampleLimits::default())
    }

    /// Also checks the motor outputs against the vehicle's MOT_PWM_MIN/MAX.
    pub fn with_limits(monitor: StreamMonitor, limits: SampleLimits) -> Self {
        Self {
            clock: VehicleClock::new(),
            monitor,
            counters: IngestCounters::default(),
            limits,
        }
    }

    pub fn step(&mut self, host_time_us: u64, message: &MavMessage) -> Option<Sample> {
        let Some(raw) = decode(message).filter(|r| plausible::check(r, &self.limits).is_ok())
        else {
            if Stream::of_message(message.message_id()).is_some() {
                self.counters.rejected_values += 1;
            } else {
                self.counters.not_telemetry += 1;
            }
            return None;
        };
        // Only samples that decoded count as the stream being alive.
        self.monitor.observe(message.message_id(), host_time_us);
        let Some(time_boot_us) = self.clock.stamp(host_time_us, raw.time) else {
            self.counters.before_clock += 1;
            return None;
        };
        self.counters.samples += 1;
        Some(Sample {
            time_boot_us,
            host_time_us,
            data: raw.data,
        })
    }

    pub fn monitor(&self) -> &StreamMonitor {
        &self.monitor
    }

    pub fn monitor_mut(&mut self) -> &mut StreamMonitor {
        &mut self.monitor
    }

    pub fn counters(&self) -> IngestCounters {
        self.counters
    }

    pub fn clock(&self) -> &VehicleClock {
        &self.clock
    }
}
