//! The tokio tasks of `nfft run`, wired one way: link → telemetry → estimator (+ allocation)
//! → uplink → link. Each task owns its state; they talk through bounded channels and watches.
//!
//! - link: `crate::link` (reader/writer, heartbeat, watchdog, reconnect, tlog); one for the
//!   bridge's whole life;
//! - telemetry: `crate::telemetry::spawn_telemetry` (stream requests, samples, stale streams);
//! - estimator: owns the [`Pipeline`]; publishes estimates, events and mixer commands;
//! - uplink: owns the channel's [`Uplink`]; frames go out in MAVLink TUNNEL messages, and the
//!   Lua script's replies come back the same way. On a lost link the Lua watchdog reverts to the
//!   nominal mixer by itself; on shutdown the uplink asks for the nominal mixer and waits for
//!   the ack (bounded).
//!
//! Telemetry, estimator and uplink live for one *session*: from a vehicle found ready
//! (`run::startup`, then the script's first channel ack) to its loss (the link's watchdog or
//! transport) or its reboot (its clock going back). Then they are dropped, the bridge waits
//! for the vehicle and runs the pre-flight again, and a new session starts from the nominal
//! mixer with a fresh estimator: what was learnt about a vehicle that rebooted, or that flew
//! on on its nominal mixer while the link was down, no longer holds.

use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{MavMessage, MavSeverity};
use tokio::sync::{mpsc, watch};

use super::announce::{Announcer, Note};
use super::estimate_log::{EstimateLogHandle, RowRecorder};
use super::events::{EventKind, IdentificationEvent};
use super::pipeline::{MixerCommand, Pipeline, PipelineConfig};
use super::reboot_watch::{RebootWatch, Stamp};
use super::startup::{bound_text, deadline, wait_set_up, ReadyStep, SetUp, StartupError};
use super::uplink_clock::UplinkClock;
use crate::channel::message::AckStatus;
use crate::channel::uplink::{kind_name, Uplink, UplinkConfig, UplinkStats};
use crate::channel::{decode, tunnel, EtaReport};
use crate::estimate::config::EstimatorConfig;
use crate::estimate::nfft::Estimate;
use crate::link::messages::{parachute_release, set_mode_land, statustext};
use crate::link::{self, LinkConfig, LinkHandle, LinkState, LinkStatus, VehicleRequirements};
use crate::model::{FactorTable, Vehicle, MAX_MOTORS};
use crate::run::uncontrollable::{Uncontrollable, UncontrollableAction};
use crate::telemetry::{
    spawn_telemetry, IngestCounters, Sample, SampleData, TelemetryConfig, TelemetryHealth,
};

pub struct BridgeConfig {
    pub link: LinkConfig,
    pub telemetry: TelemetryConfig,
    pub vehicle: Vehicle,
    pub estimator: EstimatorConfig,
    pub pipeline: PipelineConfig,
    pub uplink: UplinkConfig,
    /// Estimate, allocate and report, but send nothing that changes the vehicle.
    pub shadow: bool,
    /// Checked against the vehicle's parameters before anything starts (`run::startup`).
    pub requirements: VehicleRequirements,
    /// Bound on each wait for the vehicle (HEARTBEAT, parameters, scripts' parameters, first
    /// channel ack), at the start and after a loss; `None`: wait for ever.
    pub ready_timeout: Option<Duration>,
}

/// `nfft run --ready-timeout-s`'s default: long enough for a flight controller powered with
/// the companion to boot and start its scripts.
pub const DEFAULT_READY_TIMEOUT: Duration = Duration::from_secs(60);

/// Telemetry silent this long while the vehicle's HEARTBEAT goes on: it no longer streams to
/// us, as after a reboot quick enough for the link's watchdog not to notice (a flight
/// controller forgets the stream rates it was asked for). The streams run at up to 200 Hz;
/// the telemetry task calls one stale after 0.5 s.
const TELEMETRY_SILENCE: Duration = Duration::from_millis(2500);
/// A HEARTBEAT counts as "going on" when it came after the telemetry had been quiet this
/// long: a vehicle that died has sent its last one by then, and one that beats at 1 Hz sends
/// another before TELEMETRY_SILENCE.
const HEARTBEAT_AFTER_QUIET: Duration = Duration::from_secs(1);

/// A failed motor isolated: its shaped η̂ at 0 with every other at 1 (eq. 24).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Isolation {
    pub motor: usize,
    pub time_boot_ms: u64,
}

/// A mixer the Lua script acked as applied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AppliedMixer {
    /// Vehicle time of the latest estimate when the ack came.
    pub time_boot_ms: u64,
    pub nominal: bool,
    pub table: FactorTable,
}

/// A session found the vehicle ready: the script acked the channel (or, in shadow, the
/// pre-flight passed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ready {
    /// 0 for the first start, then one more after each loss or reboot.
    pub session: u32,
    /// Wall time since the bridge started, s.
    pub wall_s: f64,
    /// Vehicle time then (0 when no telemetry had arrived yet).
    pub time_boot_ms: u64,
}

/// What the bridge has seen and done so far: what `nfft run` logs and the demo reads.
#[derive(Clone, Debug, Default)]
pub struct BridgeReport {
    pub events: Vec<IdentificationEvent>,
    pub isolations: Vec<Isolation>,
    /// Confirmed failures the allocation could not fly, each with the action taken.
    pub uncontrollable: Vec<Uncontrollable>,
    pub applied: Vec<AppliedMixer>,
    pub latest: Option<Estimate>,
    pub estimates: u64,
    pub mixers_computed: u64,
    /// Allocation solves that ran out of the flight's budget; the last good table stayed.
    pub allocation_timeouts: u64,
    /// Telemetry samples far behind the vehicle's clock (replayed or corrupted), dropped
    /// before the estimator; a clock that stays back is a reboot instead.
    pub stale_samples: u64,
    pub uplink: UplinkStats,
    pub link: LinkStatus,
    /// The latest session's telemetry.
    pub telemetry: TelemetryHealth,
    /// The telemetry counters of every session so far (each session's ingest starts at 0).
    pub telemetry_total: IngestCounters,
    /// Frames the telemetry tasks of every session missed because they fell behind the link.
    pub telemetry_lagged_total: u64,
    /// What the bridge said about its own state, in order (`run::announce`).
    pub notes: Vec<Note>,
    /// One per session that became ready.
    pub ready: Vec<Ready>,
}

/// Runs the bridge until `stop` turns true; returns the final report.
pub async fn run_bridge(
    cfg: BridgeConfig,
    stop: watch::Receiver<bool>,
    report_tx: watch::Sender<BridgeReport>,
) -> anyhow::Result<BridgeReport> {
    run_bridge_logged(cfg, None, stop, report_tx).await
}

/// What outlives a session: the reports so far, and the uplink, whose frame sequence and
/// clock must run on (the script rejects a sequence that steps back while it still holds
/// the old one).
struct Carried {
    estimator: EstimatorReport,
    uplink: UplinkState,
    ready: Vec<Ready>,
    link: LinkStatus,
    telemetry: TelemetryHealth,
    /// The counters of the sessions that ended.
    telemetry_ended: IngestCounters,
    lagged_ended: u64,
}

/// Why a session ended.
enum SessionEnd {
    Stopped,
    /// The link went down; the text says why.
    Lost(String),
    /// The vehicle's clock went back from `from_ms` to `to_ms`.
    Rebooted {
        from_ms: u64,
        to_ms: u64,
    },
    /// Telemetry had flowed, then stopped for this long with the link up.
    Silent(Duration),
}

/// [`run_bridge`] with the estimator also feeding an estimate log (`run::estimate_log`); the
/// log's task ends when the bridge does.
pub async fn run_bridge_logged(
    cfg: BridgeConfig,
    estimate_log: Option<EstimateLogHandle>,
    mut stop: watch::Receiver<bool>,
    report_tx: watch::Sender<BridgeReport>,
) -> anyhow::Result<BridgeReport> {
    let started = Instant::now();
    // Built before any wait: a bad estimator file is no reason to wait for a vehicle. Later
    // sessions build their own, from nominal.
    let mut first_pipeline = Some(Pipeline::new(
        &cfg.vehicle,
        cfg.estimator.clone(),
        cfg.pipeline.in_flight(),
    )?);
    let report_tx = Arc::new(report_tx);
    let (link, link_task) = link::spawn(cfg.link.clone())?;
    let mut announcer = Announcer::new(link.clone(), started).publishing({
        let report_tx = report_tx.clone();
        Box::new(move |notes: &[Note]| report_tx.send_modify(|r| r.notes = notes.to_vec()))
    });
    let mut carried = Carried {
        estimator: EstimatorReport::default(),
        uplink: UplinkState::new(cfg.uplink),
        ready: Vec::new(),
        link: LinkStatus::default(),
        telemetry: TelemetryHealth::default(),
        telemetry_ended: IngestCounters::default(),
        lagged_ended: 0,
    };
    let mut session = 0u32;
    let outcome: anyhow::Result<()> = loop {
        let set_up = match wait_set_up(
            &link,
            &cfg.link,
            &cfg.requirements,
            cfg.ready_timeout,
            &mut announcer,
            &mut stop,
        )
        .await
        {
            Ok(s) => s,
            Err(StartupError::Stopped) => break Ok(()),
            Err(e) => {
                // The reasons go to the console with the error; the GCS hears the gist.
                if matches!(e, StartupError::NotReady { .. }) {
                    let _ = link.try_send(statustext(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "NFFT: bridge gave up: vehicle not ready",
                    ));
                }
                break Err(e.into());
            }
        };
        match run_session(
            &cfg,
            first_pipeline.take(),
            &link,
            &set_up,
            session,
            &mut carried,
            &mut announcer,
            &mut stop,
            &report_tx,
            estimate_log.clone(),
        )
        .await
        {
            Ok(SessionEnd::Stopped) => break Ok(()),
            Ok(SessionEnd::Lost(why)) => announcer.say(
                format!(
                    "vehicle lost ({why}): the script's watchdog puts it back on its nominal mixer; waiting for it to come back{}",
                    bound_text(cfg.ready_timeout)
                ),
                None,
            ),
            Ok(SessionEnd::Rebooted { from_ms, to_ms }) => announcer.say(
                format!(
                    "the vehicle rebooted (its clock went back from {:.3} s to {:.3} s): waiting for it to be ready again",
                    from_ms as f64 / 1e3,
                    to_ms as f64 / 1e3
                ),
                Some((MavSeverity::MAV_SEVERITY_WARNING, "NFFT: vehicle rebooted, bridge restarting")),
            ),
            Ok(SessionEnd::Silent(quiet)) => announcer.say(
                format!(
                    "telemetry stopped for {:.1} s while the vehicle's HEARTBEAT went on (a flight controller that rebooted forgets its streams): running the pre-flight again",
                    quiet.as_secs_f64()
                ),
                Some((MavSeverity::MAV_SEVERITY_WARNING, "NFFT: telemetry stopped, bridge restarting")),
            ),
            Err(e) => break Err(e),
        }
        session += 1;
    };
    // The link's latest counters, also when no session ever started.
    carried.link = link.status().borrow().clone();
    let r = carried.report(&announcer);
    report_tx.send_replace(r.clone());
    drop(link);
    let _ = tokio::time::timeout(Duration::from_secs(1), link_task).await;
    outcome.map(|()| r)
}

impl Carried {
    fn report(&self, announcer: &Announcer) -> BridgeReport {
        let mut r = build_report(
            &self.estimator,
            &self.uplink.report,
            &self.link,
            &self.telemetry,
            &(IngestCounters::default(), 0),
            announcer,
            &self.ready,
        );
        // Every session has ended by now, the latest included.
        r.telemetry_total = self.telemetry_ended;
        r.telemetry_lagged_total = self.lagged_ended;
        r
    }
}

fn build_report(
    e: &EstimatorReport,
    u: &UplinkReport,
    l: &LinkStatus,
    t: &TelemetryHealth,
    t_ended: &(IngestCounters, u64),
    announcer: &Announcer,
    ready: &[Ready],
) -> BridgeReport {
    BridgeReport {
        events: e.events.clone(),
        isolations: e.isolations.clone(),
        uncontrollable: e.uncontrollable.clone(),
        applied: u.applied.clone(),
        latest: e.latest,
        estimates: e.estimates,
        mixers_computed: e.mixers,
        allocation_timeouts: e.allocation_timeouts,
        stale_samples: e.stale_samples,
        uplink: u.stats,
        link: l.clone(),
        telemetry: t.clone(),
        telemetry_total: t_ended.0.plus(&t.counters),
        telemetry_lagged_total: t_ended.1 + t.lagged_frames,
        notes: announcer.notes().to_vec(),
        ready: ready.to_vec(),
    }
}

/// One session: telemetry, estimator and uplink on a vehicle that passed its pre-flight, until
/// stop, loss or reboot. The first channel ack is awaited here, bounded as the other steps.
#[allow(clippy::too_many_arguments)]
async fn run_session(
    cfg: &BridgeConfig,
    pipeline: Option<Pipeline>,
    link: &LinkHandle,
    set_up: &SetUp,
    session: u32,
    carried: &mut Carried,
    announcer: &mut Announcer,
    stop: &mut watch::Receiver<bool>,
    report_tx: &watch::Sender<BridgeReport>,
    estimate_log: Option<EstimateLogHandle>,
) -> anyhow::Result<SessionEnd> {
    let target = cfg.link.target_system;
    let pipeline = match pipeline {
        Some(p) => p,
        None => Pipeline::new(
            &cfg.vehicle,
            cfg.estimator.clone(),
            cfg.pipeline.in_flight(),
        )?,
    };
    let nominal = *pipeline.nominal_table();
    let (samples_tx, samples_rx) = mpsc::channel(1024);
    let telemetry = TelemetryConfig {
        target_system: target,
        target_component: set_up.vehicle_component,
        limits: set_up.sample_limits(),
        ..cfg.telemetry.clone()
    };
    // A fresh telemetry task requests the streams again: a rebooted vehicle forgot them.
    let (telemetry_health, telemetry_task) = spawn_telemetry(link, telemetry, samples_tx);

    let (mixer_tx, mixer_rx) = watch::channel::<Option<MixerCommand>>(None);
    let (ff_tx, ff_rx) = watch::channel::<Option<[f32; 3]>>(None);
    let (clock_tx, clock_rx) = watch::channel::<u64>(0);
    let (reboot_tx, mut reboot_rx) = watch::channel::<Option<(u64, u64)>>(None);
    // The latest telemetry stamp, ms (0: none yet), to say when the vehicle became ready.
    let (seen_tx, mut seen_rx) = watch::channel::<u64>(0);
    let (est_report_tx, mut est_report_rx) = watch::channel(std::mem::take(&mut carried.estimator));
    let estimator_task = tokio::spawn(estimator_task(
        pipeline,
        samples_rx,
        link.clone(),
        mixer_tx,
        ff_tx,
        clock_tx,
        reboot_tx,
        seen_tx,
        est_report_tx,
        estimate_log,
        nominal,
        // Only the companion's own flights act: --shadow changes nothing on the vehicle.
        (!cfg.shadow).then_some((target, set_up.vehicle_component)),
    ));
    let (session_over_tx, session_over_rx) = watch::channel(false);
    let (up_report_tx, mut up_report_rx) = watch::channel(carried.uplink.report.clone());
    let acks_before = carried.uplink.uplink.stats().acks_applied;
    let rejects_before = carried.uplink.uplink.stats().acks_rejected;
    let mut uplink_state = None;
    let uplink_task = if cfg.shadow {
        uplink_state = Some(std::mem::replace(
            &mut carried.uplink,
            UplinkState::new(cfg.uplink),
        ));
        None
    } else {
        let mut state = std::mem::replace(&mut carried.uplink, UplinkState::new(cfg.uplink));
        if session > 0 {
            // The old session's mixer is for an estimate that no longer holds; the script
            // has reverted by itself already, and saying so again costs one acked frame.
            state.uplink.revert();
            state.confirm_nominal = true;
        }
        Some(tokio::spawn(uplink_task(
            state,
            link.clone(),
            target,
            nominal,
            mixer_rx,
            ff_rx,
            clock_rx,
            seen_rx.clone(),
            stop.clone(),
            session_over_rx,
            up_report_tx,
        )))
    };

    let mut link_status = link.status();
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    let mut ready = false;
    // The ack may come before the first telemetry: its vehicle time is then the first stamp
    // after it, waited for a little.
    let mut acked_at: Option<(f64, Instant)> = None;
    let ack_deadline = deadline(cfg.ready_timeout);
    let mut said_waiting = false;
    let mut last_stamp = (0u64, Instant::now());
    // Vehicle HEARTBEATs counted once the telemetry had been quiet HEARTBEAT_AFTER_QUIET.
    let mut beats_when_quiet: Option<u64> = None;
    let end: anyhow::Result<SessionEnd> = loop {
        tokio::select! {
            // A task that ended fails its `changed()` at once: matching Ok keeps that from
            // spinning the loop.
            _ = tick.tick() => {}
            Ok(()) = est_report_rx.changed() => {}
            Ok(()) = up_report_rx.changed() => {}
            Ok(()) = reboot_rx.changed() => {}
            Ok(()) = seen_rx.changed(), if acked_at.is_some() && !ready => {}
            r = stop.changed() => { if r.is_err() || *stop.borrow() { break Ok(SessionEnd::Stopped); } }
        }
        let status = link_status.borrow_and_update().clone();
        if status.state != LinkState::Connected {
            break Ok(SessionEnd::Lost(
                status
                    .last_error
                    .unwrap_or_else(|| format!("{:?}", status.state)),
            ));
        }
        if let Some((from_ms, to_ms)) = *reboot_rx.borrow() {
            break Ok(SessionEnd::Rebooted { from_ms, to_ms });
        }
        let stamp = *seen_rx.borrow();
        let quiet = last_stamp.1.elapsed();
        if stamp != last_stamp.0 {
            last_stamp = (stamp, Instant::now());
            beats_when_quiet = None;
        } else if stamp > 0 && quiet >= HEARTBEAT_AFTER_QUIET {
            let beats = *beats_when_quiet.get_or_insert(status.vehicle_heartbeats);
            if quiet >= TELEMETRY_SILENCE && status.vehicle_heartbeats > beats {
                break Ok(SessionEnd::Silent(quiet));
            }
        }
        if !ready {
            let stats = up_report_rx.borrow().stats;
            if acked_at.is_none() && (cfg.shadow || stats.acks_applied > acks_before) {
                acked_at = Some((announcer.elapsed_s(), Instant::now()));
            }
            let t_ms = *seen_rx.borrow();
            if let Some((wall_s, at)) = acked_at {
                if t_ms > 0 || at.elapsed() > Duration::from_secs(1) {
                    ready = true;
                    let r = Ready {
                        session,
                        wall_s,
                        time_boot_ms: t_ms,
                    };
                    carried.ready.push(r);
                    announce_ready(announcer, cfg.shadow, &r);
                }
            } else if let Some(reason) = wrong_channel(&stats, rejects_before) {
                break Err(anyhow::anyhow!(
                    "the mixer script refuses the bridge's frames: {reason}"
                ));
            } else if ack_deadline.is_some_and(|d| Instant::now() >= d) {
                break Err(StartupError::NotReady {
                    step: ReadyStep::ChannelAck,
                    waited_s: cfg.ready_timeout.unwrap_or_default().as_secs_f64(),
                    detail: format!(
                        "{} frames sent, {} acks timed out: is NFFT_TRANSPORT 1 or 2, and does the vehicle forward TUNNEL on this link?",
                        stats.frames_sent, stats.ack_timeouts
                    ),
                }
                .into());
            } else if !said_waiting {
                said_waiting = true;
                announcer.say(
                    "pre-flight passed; waiting for the mixer script's first channel ack",
                    Some((
                        MavSeverity::MAV_SEVERITY_INFO,
                        "NFFT: pre-flight passed, waiting for ack",
                    )),
                );
            }
        }
        let r = build_report(
            &est_report_rx.borrow(),
            &up_report_rx.borrow(),
            &status,
            &telemetry_health.borrow(),
            &(carried.telemetry_ended, carried.lagged_ended),
            announcer,
            &carried.ready,
        );
        report_tx.send_replace(r);
    };
    let stopping = matches!(end, Ok(SessionEnd::Stopped));
    if !stopping {
        let _ = session_over_tx.send(true);
    }
    if let Some(t) = uplink_task {
        // The uplink task restores the nominal mixer on stop, bounded; give it that long.
        match tokio::time::timeout(Duration::from_secs(3), t).await {
            Ok(Ok(state)) => uplink_state = Some(state),
            _ => {
                // Lost with the task: start the next session on a new uplink, reports kept.
                let mut fresh = UplinkState::new(cfg.uplink);
                fresh.report = up_report_rx.borrow().clone();
                uplink_state = Some(fresh);
            }
        }
    }
    carried.uplink = uplink_state.unwrap_or_else(|| UplinkState::new(cfg.uplink));
    // Dropping telemetry ends the estimator once it has drained what was queued.
    telemetry_task.abort();
    carried.estimator = match tokio::time::timeout(Duration::from_secs(2), estimator_task).await {
        Ok(Ok(r)) => r,
        _ => est_report_rx.borrow().clone(),
    };
    carried.link = link.status().borrow().clone();
    carried.telemetry = telemetry_health.borrow().clone();
    carried.telemetry_ended = carried.telemetry_ended.plus(&carried.telemetry.counters);
    carried.lagged_ended += carried.telemetry.lagged_frames;
    end
}

fn announce_ready(announcer: &mut Announcer, shadow: bool, r: &Ready) {
    let when = match r.time_boot_ms {
        0 => format!("{:.1} s after start (no telemetry yet)", r.wall_s),
        t => format!(
            "{:.1} s after start, vehicle time {:.3} s",
            r.wall_s,
            t as f64 / 1e3
        ),
    };
    let (text, gcs) = match (r.session, shadow) {
        (0, false) => (
            format!("ready: the mixer script acked the channel, {when}"),
            "NFFT: bridge up",
        ),
        (0, true) => (
            format!("ready (shadow: nothing is sent to the vehicle), {when}"),
            "NFFT: bridge up (shadow)",
        ),
        (_, false) => (
            format!("back: pre-flight passed again and the script acked; estimator and allocation restarted from nominal, {when}"),
            "NFFT: bridge up again, from nominal",
        ),
        (_, true) => (
            format!("back (shadow): pre-flight passed again; estimator restarted from nominal, {when}"),
            "NFFT: bridge up again (shadow)",
        ),
    };
    announcer.say(text, Some((MavSeverity::MAV_SEVERITY_INFO, gcs)));
}

/// A rejection that waiting will not cure: the script and the bridge disagree on the channel.
fn wrong_channel(stats: &UplinkStats, rejects_before: u64) -> Option<String> {
    if stats.acks_rejected == rejects_before {
        return None;
    }
    match stats.last_reject {
        Some((k, AckStatus::BadVersion)) => Some(format!(
            "it rejected a {} frame as another channel version: install the lua/nfft_mixer.lua of this nfft",
            kind_name(k)
        )),
        _ => None,
    }
}

#[derive(Clone, Debug, Default)]
struct EstimatorReport {
    events: Vec<IdentificationEvent>,
    isolations: Vec<Isolation>,
    latest: Option<Estimate>,
    estimates: u64,
    mixers: u64,
    allocation_timeouts: u64,
    /// Timed samples far behind the vehicle's clock, dropped (`run::reboot_watch`).
    stale_samples: u64,
    /// Confirmed failures the allocation could not fly, and what was done.
    uncontrollable: Vec<Uncontrollable>,
}

/// Takes the configured action on a confirmed uncontrollable failure (the command first, it is
/// what saves the vehicle), and says so.
async fn act_on_uncontrollable(link: &LinkHandle, act_on: Option<(u8, u8)>, u: &Uncontrollable) {
    let motors = u
        .motor_numbers()
        .iter()
        .map(|m| m.to_string())
        .collect::<Vec<_>>()
        .join("+");
    let (text, command) = match (u.action, act_on) {
        (UncontrollableAction::None, _) => {
            (format!("NFFT: motor {motors} lost, cannot fly it"), None)
        }
        (a, None) => (
            format!(
                "NFFT: motor {motors} lost, cannot fly it (shadow: no {})",
                a.name()
            ),
            None,
        ),
        (UncontrollableAction::Parachute, Some((s, c))) => (
            format!("NFFT: motor {motors} lost, cannot fly it: parachute"),
            Some(parachute_release(s, c)),
        ),
        (UncontrollableAction::Land, Some((s, c))) => (
            format!("NFFT: motor {motors} lost, cannot fly it: LAND"),
            Some(set_mode_land(s, c)),
        ),
    };
    if let Some(m) = command {
        let _ = link.send(m).await;
    }
    let _ = link
        .send(statustext(MavSeverity::MAV_SEVERITY_EMERGENCY, &text))
        .await;
}

fn isolated_motor(e: &Estimate) -> Option<usize> {
    let m = e.motor_count;
    let failed: Vec<usize> = (0..m).filter(|&i| e.eta[i] <= 0.0).collect();
    (failed.len() == 1 && (0..m).all(|i| i == failed[0] || e.eta[i] >= 1.0)).then(|| failed[0] + 1)
}

#[allow(clippy::too_many_arguments)]
async fn estimator_task(
    mut pipeline: Pipeline,
    mut samples: mpsc::Receiver<Sample>,
    link: LinkHandle,
    mixer_tx: watch::Sender<Option<MixerCommand>>,
    ff_tx: watch::Sender<Option<[f32; 3]>>,
    clock_tx: watch::Sender<u64>,
    reboot_tx: watch::Sender<Option<(u64, u64)>>,
    seen_tx: watch::Sender<u64>,
    report_tx: watch::Sender<EstimatorReport>,
    log: Option<EstimateLogHandle>,
    nominal: FactorTable,
    act_on: Option<(u8, u8)>,
) -> EstimatorReport {
    // The session's counts and events add to the bridge's so far.
    let mut report = report_tx.borrow().clone();
    let mut clock = RebootWatch::default();
    let mut new_events = Vec::new();
    let mut isolated: Option<usize> = None;
    let mut last_publish = Instant::now();
    let mut recorder = RowRecorder::starting_with(nominal);
    let mut was_exciting = false;
    while let Some(s) = samples.recv().await {
        // HEARTBEAT and ESC_TELEMETRY carry no vehicle time: their stamps are the last one
        // run on by the host clock, so they say nothing of the vehicle's clock or streams.
        let timed = !matches!(s.data, SampleData::Heartbeat(_) | SampleData::Esc(_));
        if timed {
            match clock.observe(s.time_boot_us) {
                Stamp::Fresh => {}
                Stamp::Stale => {
                    report.stale_samples += 1;
                    continue;
                }
                Stamp::Rebooted { from_us, to_us } => {
                    // This estimator's state belongs to the vehicle before its reboot.
                    let _ = reboot_tx.send(Some((from_us / 1000, to_us / 1000)));
                    break;
                }
            }
            let latest = clock.latest_us().unwrap_or(s.time_boot_us);
            seen_tx.send_if_modified(|ms| {
                let changed = *ms != latest / 1000;
                *ms = latest / 1000;
                changed
            });
        }
        let started = Instant::now();
        let Some(e) = pipeline.push(&s) else { continue };
        let estimator_us = micros(started);
        let t_ms = e.time_us / 1000;
        let _ = clock_tx.send(e.time_us / 1000);
        report.estimates += 1;
        report.latest = Some(e);
        if !pipeline.flying() {
            if let Some(log) = &log {
                log.log(
                    recorder
                        .row(&e, false, estimator_us, None)
                        .with_timeouts(&pipeline),
                );
            }
            continue;
        }
        pipeline.take_events(&mut new_events);
        for ev in new_events.drain(..) {
            let text = match ev.kind {
                EventKind::Identified => format!(
                    "NFFT: motor {} failed, eff {:.2}",
                    ev.motor, ev.effectiveness
                ),
                EventKind::Cleared => format!("NFFT: motor {} healthy again", ev.motor),
            };
            let _ = link.try_send(statustext(MavSeverity::MAV_SEVERITY_WARNING, &text));
            report.events.push(ev);
        }
        let exciting = pipeline.exciting();
        if exciting != was_exciting {
            was_exciting = exciting;
            let text = if exciting {
                "NFFT: failure ambiguous, exciting"
            } else {
                "NFFT: excitation ended"
            };
            let _ = link.try_send(statustext(MavSeverity::MAV_SEVERITY_WARNING, text));
        }
        let iso = isolated_motor(&e);
        if iso != isolated {
            if let Some(motor) = iso {
                report.isolations.push(Isolation {
                    motor,
                    time_boot_ms: t_ms,
                });
            }
            isolated = iso;
        }
        let alloc_started = Instant::now();
        let command = pipeline.allocate(&e);
        if let Some(u) = pipeline.uncontrollable(&e) {
            act_on_uncontrollable(&link, act_on, &u).await;
            report.uncontrollable.push(u);
        }
        report.allocation_timeouts = pipeline.allocation_timeouts();
        if let Some(log) = &log {
            let allocation = command.as_ref().map(|c| (c, micros(alloc_started)));
            log.log(
                recorder
                    .row(&e, true, estimator_us, allocation)
                    .with_timeouts(&pipeline),
            );
        }
        if let Some(cmd) = command {
            report.mixers += 1;
            // A trim-only update repeats the last solve's decision; it was announced then.
            if let (false, crate::allocate::Decision::DroppedAxis(axis)) =
                (cmd.trim_only, cmd.decision)
            {
                let text = if cmd.yaw_one_sided {
                    format!("NFFT: {axis} one-sided now, lowest priority")
                } else {
                    format!("NFFT: {axis} no longer controllable, dropped")
                };
                let _ = link.try_send(statustext(MavSeverity::MAV_SEVERITY_CRITICAL, &text));
            }
            let _ = mixer_tx.send(Some(cmd));
        }
        let ff = pipeline
            .feedforward_ned_mps2(&e)
            .map(|a| [a.x as f32, a.y as f32, a.z as f32]);
        ff_tx.send_if_modified(|cur| {
            let changed = *cur != ff;
            *cur = ff;
            changed
        });
        // Publishing the whole report on every 200 Hz estimate would copy it needlessly.
        if last_publish.elapsed() >= Duration::from_millis(20) {
            last_publish = Instant::now();
            let _ = report_tx.send(report.clone());
        }
    }
    let _ = report_tx.send(report.clone());
    report
}

#[derive(Clone, Debug, Default)]
struct UplinkReport {
    applied: Vec<AppliedMixer>,
    stats: UplinkStats,
}

/// The uplink and what it has said, handed from one session to the next.
struct UplinkState {
    uplink: Uplink,
    clock: UplinkClock,
    report: UplinkReport,
    last_applied: Option<FactorTable>,
    /// A revert was asked at the session's start: its ack is the vehicle on nominal.
    confirm_nominal: bool,
}

impl UplinkState {
    fn new(cfg: UplinkConfig) -> Self {
        Self {
            uplink: Uplink::new(cfg),
            clock: UplinkClock::new(Instant::now()),
            report: UplinkReport::default(),
            last_applied: None,
            confirm_nominal: false,
        }
    }
}

/// Runs until the stop (after restoring the nominal mixer, bounded) or the session's end (at
/// once: the link is gone or the vehicle rebooted, and its script reverted by itself).
#[allow(clippy::too_many_arguments)]
async fn uplink_task(
    mut state: UplinkState,
    link: LinkHandle,
    target_system: u8,
    nominal: FactorTable,
    mut mixer_rx: watch::Receiver<Option<MixerCommand>>,
    mut ff_rx: watch::Receiver<Option<[f32; 3]>>,
    clock_rx: watch::Receiver<u64>,
    seen_rx: watch::Receiver<u64>,
    mut stop: watch::Receiver<bool>,
    mut session_over: watch::Receiver<bool>,
    report_tx: watch::Sender<UplinkReport>,
) -> UplinkState {
    // The Lua mixer script listens on the autopilot's component.
    const TARGET_COMPONENT: u8 = 1;
    // The latest telemetry's stamp, not only the latest estimate's: before take-off there are
    // no estimates, and a clock run on by the wall alone paced the heartbeats at 100 ms of wall
    // time, 400 ms of vehicle time at SITL's --speedup 4, the script's NFFT_TIMEOUT: it
    // reported the companion link silent and back every second or so.
    let vehicle_ms = |estimate: &watch::Receiver<u64>, seen: &watch::Receiver<u64>| {
        Some((*estimate.borrow()).max(*seen.borrow())).filter(|t| *t > 0)
    };
    let mut inbound = link.subscribe();
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut stopping: Option<Instant> = None;
    let UplinkState {
        uplink,
        clock,
        report,
        last_applied,
        confirm_nominal,
    } = &mut state;
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            r = mixer_rx.changed(), if stopping.is_none() => {
                if r.is_err() { continue; }
                let cmd = *mixer_rx.borrow_and_update();
                if let Some(cmd) = cmd {
                    if cmd.nominal { uplink.revert(); } else if let Err(e) = uplink.set_table(&cmd.table) {
                        let _ = link.try_send(statustext(MavSeverity::MAV_SEVERITY_ERROR, &format!("NFFT: mixer refused before sending: {e}")));
                    }
                    // What the script tells the pilot; a bad estimate only costs the announcement.
                    if let Ok(e) = EtaReport::new(&cmd.eta[..cmd.table.len()]) {
                        uplink.set_estimate(e);
                    }
                }
            }
            r = ff_rx.changed(), if stopping.is_none() => {
                if r.is_err() { continue; }
                if let Some(a) = *ff_rx.borrow_and_update() {
                    let _ = uplink.set_feedforward(a);
                }
            }
            r = inbound.recv() => {
                if let Ok(frame) = r {
                    if let MavMessage::TUNNEL(t) = &frame.message {
                        if let Ok(bytes) = tunnel::unwrap(t) {
                            if let Ok((_, msg)) = decode(bytes) {
                                uplink.on_reply(clock.now_ms(vehicle_ms(&clock_rx, &seen_rx), Instant::now()), &msg);
                            }
                        }
                    }
                }
            }
            r = stop.changed(), if stopping.is_none() => {
                if r.is_err() || *stop.borrow() {
                    uplink.revert();
                    stopping = Some(Instant::now());
                }
            }
            r = session_over.changed() => {
                if r.is_err() || *session_over.borrow() {
                    break;
                }
            }
        }
        let now = clock.now_ms(vehicle_ms(&clock_rx, &seen_rx), Instant::now());
        while let Some(frame) = uplink.poll(now) {
            if let Ok(msg) = tunnel::wrap(frame, target_system, TARGET_COMPONENT) {
                let _ = link.try_send(msg);
            }
        }
        // A revert the script acked leaves no applied table, but the vehicle flies its nominal
        // one: counted as that, so each switch back is recorded and the next failure table is
        // announced again.
        let applied = uplink.applied_table().copied().or_else(|| {
            uplink
                .vehicle_on_nominal()
                .then(|| crate::channel::uplink::quantised(&nominal))
        });
        if applied != *last_applied {
            if let Some(table) = applied {
                let is_nominal = table == crate::channel::uplink::quantised(&nominal);
                // Trim updates re-send the failure table often; the GCS hears of the switches.
                let announce = match report.applied.last() {
                    Some(prev) => prev.nominal != is_nominal,
                    None => !is_nominal,
                };
                if announce {
                    let text = if is_nominal {
                        "NFFT: nominal mixer restored"
                    } else {
                        "NFFT: failure mixer applied"
                    };
                    let _ = link.try_send(statustext(MavSeverity::MAV_SEVERITY_WARNING, text));
                }
                report.applied.push(AppliedMixer {
                    // Before this session's first estimate, the latest telemetry's time.
                    time_boot_ms: (*clock_rx.borrow()).max(*seen_rx.borrow()),
                    nominal: is_nominal,
                    table,
                });
            }
            *last_applied = applied;
        }
        if *confirm_nominal && uplink.vehicle_on_nominal() {
            *confirm_nominal = false;
            // The session before ended on a failure mixer: the vehicle's switch back is news.
            if report.applied.last().is_some_and(|a| !a.nominal) {
                report.applied.push(AppliedMixer {
                    // No estimate yet in this session: the latest telemetry's time.
                    time_boot_ms: *seen_rx.borrow(),
                    nominal: true,
                    table: crate::channel::uplink::quantised(&nominal),
                });
            }
        }
        report.stats = uplink.stats();
        let _ = report_tx.send(report.clone());
        if let Some(since) = stopping {
            let back_to_nominal =
                report.applied.last().is_some_and(|a| a.nominal) || report.applied.is_empty();
            if back_to_nominal || since.elapsed() > Duration::from_secs(2) {
                break;
            }
        }
    }
    state
}

fn micros(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e6
}

/// The motors of `eta` as a short text: `1.00 0.00 ...`.
pub fn eta_text(eta: &[f64; MAX_MOTORS], m: usize) -> String {
    eta[..m]
        .iter()
        .map(|v| format!("{v:.2}"))
        .collect::<Vec<_>>()
        .join(" ")
}
