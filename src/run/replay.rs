//! `nfft replay`: the bridge's pipeline re-run offline on a recorded .tlog.
//!
//! The log's frames go through the same telemetry ingest and the same [`Pipeline`] as in
//! flight; only the clock is the log's. What it reports is on the vehicle's clock
//! (`time_boot_ms`), so it can be compared with the flight controller's own log.
//!
//! Nothing is dropped silently: the records read, undecodable and skipped are counted, each
//! jump of the host's or the vehicle's clock is reported and replayed past, a file that is not
//! a tlog is refused, and so is a log whose own parameters contradict the vehicle file.

pub mod summary;
pub mod vehicle_check;

use std::collections::BTreeMap;
use std::path::Path;

use mavlink::dialects::ardupilotmega::MavMessage;

use crate::estimate::config::EstimatorConfig;
use crate::link::tlog::{Tlog, TlogError};
use crate::model::{Vehicle, MAX_MOTORS};
use crate::telemetry::{MotorPwmRange, SampleLimits, StreamMonitor, TelemetryIngest, ALL_STREAMS};

use super::estimate_log::{EstimateLogRow, RowRecorder};
use super::events::IdentificationEvent;
use super::pipeline::{Pipeline, PipelineConfig, PipelineError};
use super::uncontrollable::UncontrollableCall;

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Tlog(#[from] TlogError),
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    #[error(
        "not a MAVLink telemetry log (.tlog): only {good_bytes} of its {bytes} bytes are in \
         records whose CRC checks ({frames} such records)"
    )]
    NotTlog {
        bytes: u64,
        good_bytes: u64,
        frames: u64,
    },
    #[error("the log was not flown by {path}: {}; --force replays it anyway", .mismatches.join("; "))]
    WrongVehicle {
        path: String,
        mismatches: Vec<String>,
    },
}

/// Which clock jumped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// The logger's timestamps (ms since the Unix epoch).
    Host,
    /// The vehicle's time_boot_ms; a step back is a reboot.
    Vehicle,
}

/// A jump of one clock between two consecutive records (or samples).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ClockGap {
    pub clock: Clock,
    /// 1-based number of the record after the jump.
    pub record: u64,
    pub from_ms: u64,
    pub to_ms: u64,
}

/// Larger steps than this, forward or back, are reported as gaps. Telemetry arrives at tens of
/// Hz and HEARTBEATs at 1 Hz, so two seconds without a record is no ordinary pause.
const GAP_US: u64 = 2_000_000;

#[derive(Clone, Debug, Default)]
pub struct ReplayOptions {
    /// Replay even when the log's parameters contradict the vehicle file.
    pub force: bool,
    /// Names the vehicle file in the refusal.
    pub vehicle_path: String,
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
    /// The estimate could not tell the suspected motors from another set.
    pub ambiguous: bool,
    /// While ambiguous, the motors it could not tell apart (bit i = motor i+1).
    pub candidates: u16,
    /// The detection stage was in alarm (estimate/detect.rs), and its input.
    pub alarm: bool,
    pub innovation: crate::estimate::detect::Innovation,
}

#[derive(Clone, Debug, Default)]
pub struct ReplayOutcome {
    pub events: Vec<IdentificationEvent>,
    pub history: Vec<EstimateRow>,
    pub motor_count: usize,
    pub records: u64,
    pub undecodable: u64,
    /// Records from other sources than the vehicle (its first real autopilot's HEARTBEAT):
    /// the companion's or a ground station's own messages, not replayed.
    pub other_sources: u64,
    /// Bytes thrown away between records (damage, a truncated tail).
    pub skipped_bytes: u64,
    pub gaps: Vec<ClockGap>,
    /// The log's PARAM_VALUEs (the last value of each).
    pub params: BTreeMap<String, f32>,
    /// How the log contradicts the vehicle file, when replayed with `force`.
    pub vehicle_mismatches: Vec<String>,
    pub mixer_updates: u64,
    /// Every estimate as `nfft run`'s estimate log holds it (allocation and timings included).
    pub log: Vec<EstimateLogRow>,
    /// One entry per failure found: onset, clear and settled η̂ (summary.rs).
    pub failures: Vec<summary::FailureSummary>,
    /// The stretches in which the estimate was ambiguous, with their candidate motors.
    pub ambiguities: Vec<summary::AmbiguitySummary>,
    /// The stretches in which the detection stage was in alarm.
    pub alarms: Vec<summary::AlarmSummary>,
    /// Confirmed failures the allocation refused (run/uncontrollable.rs), with the action the
    /// estimator configuration names: what `nfft run` would have done.
    pub uncontrollable: Vec<UncontrollableCall>,
}

/// Replays `tlog` through the pipeline for `vehicle`, refusing a log whose parameters
/// contradict it. Estimation counts only while the vehicle reports itself armed, as the live
/// bridge does.
pub fn replay(
    tlog: &Path,
    vehicle: &Vehicle,
    est: EstimatorConfig,
    cfg: PipelineConfig,
) -> Result<ReplayOutcome, ReplayError> {
    let opts = ReplayOptions {
        force: false,
        vehicle_path: format!("the vehicle file {}", vehicle.name),
    };
    replay_with(tlog, vehicle, est, cfg, &opts)
}

/// What a first pass over the log finds: whether it is a tlog at all, and its parameters.
struct Survey {
    good_bytes: u64,
    frames: u64,
    params: BTreeMap<String, f32>,
    /// (system, component) of the first HEARTBEAT from a real autopilot: the vehicle.
    vehicle: Option<(u32, u8)>,
}

fn survey(log: &Tlog) -> Survey {
    let mut s = Survey {
        good_bytes: 0,
        frames: 0,
        params: BTreeMap::new(),
        vehicle: None,
    };
    for rec in log.raw_records() {
        if rec.decode().is_none() {
            continue;
        }
        s.frames += 1;
        s.good_bytes += rec.to_bytes().len() as u64;
    }
    s.vehicle = log.vehicle_source();
    // The vehicle's parameters only: a companion or ground station may log its own.
    for rec in log.raw_records() {
        let Some((header, MavMessage::PARAM_VALUE(p))) = rec.decode() else {
            continue;
        };
        if s.vehicle
            .is_some_and(|v| v != (header.system_id, header.component_id))
        {
            continue;
        }
        if let Ok(name) = p.param_id.to_str() {
            s.params.insert(name.to_string(), p.param_value);
        }
    }
    s
}

/// `replay` with options: `force` replays a log the vehicle file does not match.
pub fn replay_with(
    tlog: &Path,
    vehicle: &Vehicle,
    est: EstimatorConfig,
    cfg: PipelineConfig,
    opts: &ReplayOptions,
) -> Result<ReplayOutcome, ReplayError> {
    let log = Tlog::open(tlog)?;
    let found = survey(&log);
    // Damage costs a tlog a few records; random bytes hold a CRC-valid frame by chance only.
    if found.frames == 0 || found.good_bytes * 2 < log.len() as u64 {
        return Err(ReplayError::NotTlog {
            bytes: log.len() as u64,
            good_bytes: found.good_bytes,
            frames: found.frames,
        });
    }
    let mismatches =
        vehicle_check::mismatches(&found.params, "the log's", vehicle, &opts.vehicle_path);
    if !mismatches.is_empty() && !opts.force {
        return Err(ReplayError::WrongVehicle {
            path: opts.vehicle_path.clone(),
            mismatches,
        });
    }
    // Motor outputs outside the vehicle file's MOT_PWM range are refused, as live.
    let chain = vehicle.output_chain();
    let servos: Vec<u8> = vehicle.rotors().iter().map(|r| r.motor).collect();
    let limits = SampleLimits {
        motor_pwm: Some(MotorPwmRange::new(
            chain.pwm_min_us as f32,
            chain.pwm_max_us as f32,
            &servos,
        )),
    };
    let fresh_ingest =
        || TelemetryIngest::with_limits(StreamMonitor::new(&ALL_STREAMS, 0, 1_000_000), limits);
    let mut pipeline = Pipeline::new(vehicle, est.clone(), cfg)?;
    let mut ingest = fresh_ingest();
    let m = vehicle.motor_count();
    let mut out = ReplayOutcome {
        motor_count: m,
        params: found.params,
        vehicle_mismatches: mismatches,
        ..ReplayOutcome::default()
    };
    let mut recorder = RowRecorder::starting_with(*pipeline.nominal_table());
    let mut last_host_us: Option<u64> = None;
    let mut last_boot_us: Option<u64> = None;
    let mut raw = log.raw_records();
    for rec in raw.by_ref() {
        out.records += 1;
        if let Some(gap) = jump(Clock::Host, last_host_us, rec.time_us, out.records) {
            out.gaps.push(gap);
        }
        last_host_us = Some(rec.time_us);
        let Some((header, message)) = rec.decode() else {
            out.undecodable += 1;
            continue;
        };
        // What the companion or a ground station sent is in the log too (`nfft run --tlog`,
        // MAVProxy): the bridge estimates from the vehicle's messages alone, and a companion's
        // HEARTBEAT (never armed) would read as a disarm and restart the estimator.
        if found
            .vehicle
            .is_some_and(|v| v != (header.system_id, header.component_id))
        {
            out.other_sources += 1;
            continue;
        }
        let Some(sample) = ingest.step(rec.time_us, &message) else {
            continue;
        };
        if let Some(gap) = jump(
            Clock::Vehicle,
            last_boot_us,
            sample.time_boot_us,
            out.records,
        ) {
            out.gaps.push(gap);
            if gap.to_ms < gap.from_ms {
                // A reboot: the filters' state belongs to the flight before it.
                pipeline = Pipeline::new(vehicle, est.clone(), cfg)?;
                ingest = fresh_ingest();
                last_boot_us = None;
                continue;
            }
        }
        last_boot_us = Some(sample.time_boot_us);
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
            ambiguous: e.ambiguous,
            candidates: e.candidates,
            alarm: e.detection.alarm,
            innovation: e.innovation,
        });
        pipeline.take_events(&mut out.events);
        let alloc_started = std::time::Instant::now();
        let command = armed.then(|| pipeline.allocate(&e)).flatten();
        let allocation_us = alloc_started.elapsed().as_secs_f64() * 1e6;
        if command.is_some() {
            out.mixer_updates += 1;
        }
        if let Some(u) = armed.then(|| pipeline.uncontrollable(&e)).flatten() {
            out.uncontrollable.push(UncontrollableCall::from(&u));
        }
        out.log.push(recorder.row(
            &e,
            armed,
            estimator_us,
            command.as_ref().map(|c| (c, allocation_us)),
        ));
    }
    out.skipped_bytes = raw.resync_bytes();
    out.failures = summary::failures(&out.events, &out.history);
    out.ambiguities = summary::ambiguities(&out.history, m);
    out.alarms = summary::alarms(&out.history);
    Ok(out)
}

/// The gap between `last` and `now` (µs), if it is one.
fn jump(clock: Clock, last: Option<u64>, now: u64, record: u64) -> Option<ClockGap> {
    let last = last?;
    (now.abs_diff(last) > GAP_US).then_some(ClockGap {
        clock,
        record,
        from_ms: last / 1000,
        to_ms: now / 1000,
    })
}
