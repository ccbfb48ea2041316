//! `nfft replay`: the bridge's pipeline re-run offline on a recorded .tlog.
//!
//! The log's frames go through the same telemetry ingest and the same [`Pipeline`] as in
//! flight; only the clock is the log's. What it reports is on the vehicle's clock
//! (`time_boot_ms`), so it can be compared with the flight controller's own log.

use std::path::Path;

use crate::estimate::config::EstimatorConfig;
use crate::link::tlog::{Tlog, TlogError};
use crate::model::{Vehicle, MAX_MOTORS};
use crate::telemetry::{StreamMonitor, TelemetryIngest, ALL_STREAMS};

use super::pipeline::{Pipeline, PipelineConfig, PipelineError};

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Tlog(#[from] TlogError),
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum EventKind {
    Identified,
    Cleared,
}

/// A motor's effectiveness estimate crossing ζ (eq. 24's "healthy" threshold) one way or the other.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FailureEvent {
    /// ArduPilot motor number, 1-based.
    pub motor: usize,
    pub kind: EventKind,
    pub time_boot_ms: u64,
    /// The optimiser's η̂ (before eq. 24 shaping) at that moment.
    pub effectiveness: f64,
}

/// One row of the estimate's history, for plots and tests.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimateRow {
    pub time_boot_ms: u64,
    pub eta_raw: [f64; MAX_MOTORS],
    pub eta: [f64; MAX_MOTORS],
    pub residual_force_ned_n: [f64; 3],
    /// Armed and airborne: the rows the bridge would act on.
    pub armed: bool,
}

#[derive(Clone, Debug, Default)]
pub struct ReplayOutcome {
    pub events: Vec<FailureEvent>,
    pub history: Vec<EstimateRow>,
    pub motor_count: usize,
    pub records: u64,
    pub undecodable: u64,
    pub mixer_updates: u64,
}

/// Tracks which motors are below ζ and turns crossings into events. A crossing counts once
/// it has held for `confirm_ms`: a motor coming back to life shakes its neighbours' estimates
/// for a few updates, and an operator must not be told of a failure that lasted 10 ms.
#[derive(Clone, Debug)]
pub struct EventDetector {
    zeta: f64,
    confirm_ms: u64,
    degraded: [bool; MAX_MOTORS],
    /// Since when the estimate has been on the other side of ζ, if it has.
    crossing_since_ms: [Option<u64>; MAX_MOTORS],
}

/// How long a crossing of ζ must hold before it is an event.
pub const DEFAULT_CONFIRM_MS: u64 = 50;

impl EventDetector {
    pub fn new(zeta: f64, confirm_ms: u64) -> Self {
        EventDetector {
            zeta,
            confirm_ms,
            degraded: [false; MAX_MOTORS],
            crossing_since_ms: [None; MAX_MOTORS],
        }
    }

    pub fn is_degraded(&self, motor_index: usize) -> bool {
        self.degraded.get(motor_index).copied().unwrap_or(false)
    }

    /// Feeds one estimate; events are stamped with the time the crossing began.
    pub fn observe(&mut self, time_boot_ms: u64, eta_raw: &[f64], out: &mut Vec<FailureEvent>) {
        for (i, &e) in eta_raw.iter().enumerate().take(MAX_MOTORS) {
            let below = e < self.zeta;
            if below == self.degraded[i] {
                self.crossing_since_ms[i] = None;
                continue;
            }
            let since = *self.crossing_since_ms[i].get_or_insert(time_boot_ms);
            if time_boot_ms >= since + self.confirm_ms {
                self.degraded[i] = below;
                self.crossing_since_ms[i] = None;
                let kind = if below {
                    EventKind::Identified
                } else {
                    EventKind::Cleared
                };
                out.push(FailureEvent {
                    motor: i + 1,
                    kind,
                    time_boot_ms: since,
                    effectiveness: e,
                });
            }
        }
    }
}

/// Replays `tlog` through the pipeline for `vehicle`. Estimation counts only while the
/// vehicle reports itself armed, as the live bridge does.
pub fn replay(
    tlog: &Path,
    vehicle: &Vehicle,
    est: EstimatorConfig,
    cfg: PipelineConfig,
) -> Result<ReplayOutcome, ReplayError> {
    let mut pipeline = Pipeline::new(vehicle, est, cfg)?;
    let log = Tlog::open(tlog)?;
    let mut ingest = TelemetryIngest::new(StreamMonitor::new(&ALL_STREAMS, 0, 1_000_000));
    let m = vehicle.motor_count();
    let mut out = ReplayOutcome {
        motor_count: m,
        ..ReplayOutcome::default()
    };
    for rec in log.raw_records() {
        out.records += 1;
        let Some((_, message)) = rec.decode() else {
            out.undecodable += 1;
            continue;
        };
        let Some(sample) = ingest.step(rec.time_us, &message) else {
            continue;
        };
        let Some(e) = pipeline.push(&sample) else {
            continue;
        };
        let t_ms = e.time_us / 1000;
        let armed = pipeline.flying();
        out.history.push(EstimateRow {
            time_boot_ms: t_ms,
            eta_raw: e.eta_raw,
            eta: e.eta,
            residual_force_ned_n: [
                e.residual_force_ned_n.x,
                e.residual_force_ned_n.y,
                e.residual_force_ned_n.z,
            ],
            armed,
        });
        pipeline.take_events(&mut out.events);
        if armed && pipeline.allocate(&e).is_some() {
            out.mixer_updates += 1;
        }
    }
    Ok(out)
}
