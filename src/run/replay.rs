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

use super::estimate_log::{EstimateLogRow, RowRecorder};
use super::events::IdentificationEvent;
use super::pipeline::{Pipeline, PipelineConfig, PipelineError};

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Tlog(#[from] TlogError),
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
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
    pub events: Vec<IdentificationEvent>,
    pub history: Vec<EstimateRow>,
    pub motor_count: usize,
    pub records: u64,
    pub undecodable: u64,
    pub mixer_updates: u64,
    /// Every estimate as `nfft run`'s estimate log holds it (allocation and timings included).
    pub log: Vec<EstimateLogRow>,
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
    let mut recorder = RowRecorder::starting_with(*pipeline.nominal_table());
    for rec in log.raw_records() {
        out.records += 1;
        let Some((_, message)) = rec.decode() else {
            out.undecodable += 1;
            continue;
        };
        let Some(sample) = ingest.step(rec.time_us, &message) else {
            continue;
        };
        let started = std::time::Instant::now();
        let Some(e) = pipeline.push(&sample) else {
            continue;
        };
        let estimator_us = started.elapsed().as_secs_f64() * 1e6;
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
        let alloc_started = std::time::Instant::now();
        let command = armed.then(|| pipeline.allocate(&e)).flatten();
        let allocation_us = alloc_started.elapsed().as_secs_f64() * 1e6;
        if command.is_some() {
            out.mixer_updates += 1;
        }
        out.log.push(recorder.row(
            &e,
            armed,
            estimator_us,
            command.as_ref().map(|c| (c, allocation_us)),
        ));
    }
    Ok(out)
}
