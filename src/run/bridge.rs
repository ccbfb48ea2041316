//! The tokio tasks of `nfft run`, wired one way: link → telemetry → estimator (+ allocation)
//! → uplink → link. Each task owns its state; they talk through bounded channels and watches.
//!
//! - link: `crate::link` (reader/writer, heartbeat, watchdog, reconnect, tlog);
//! - telemetry: `crate::telemetry::spawn_telemetry` (stream requests, samples, stale streams);
//! - estimator: owns the [`Pipeline`]; publishes estimates, events and mixer commands;
//! - uplink: owns the channel's [`Uplink`]; frames go out in MAVLink TUNNEL messages, and the
//!   Lua script's replies come back the same way. On a lost link the Lua watchdog reverts to the
//!   nominal mixer by itself; on shutdown the uplink asks for the nominal mixer and waits for
//!   the ack (bounded).

use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{MavMessage, MavSeverity};
use tokio::sync::{mpsc, watch};

use super::estimate_log::{EstimateLogHandle, RowRecorder};
use super::events::{EventKind, IdentificationEvent};
use super::pipeline::{MixerCommand, Pipeline, PipelineConfig};
use super::startup::{connect_and_check, StartupConfig};
use super::uplink_clock::UplinkClock;
use crate::channel::uplink::{Uplink, UplinkConfig, UplinkStats};
use crate::channel::{decode, tunnel};
use crate::estimate::config::EstimatorConfig;
use crate::estimate::nfft::Estimate;
use crate::link::messages::statustext;
use crate::link::{LinkConfig, LinkHandle, LinkStatus, VehicleRequirements};
use crate::model::{FactorTable, Vehicle, MAX_MOTORS};
use crate::telemetry::{Sample, TelemetryConfig, TelemetryHealth};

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
}

/// How long the bridge waits for the vehicle's first HEARTBEAT before it gives up.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(15);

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

/// What the bridge has seen and done so far: what `nfft run` logs and the demo reads.
#[derive(Clone, Debug, Default)]
pub struct BridgeReport {
    pub events: Vec<IdentificationEvent>,
    pub isolations: Vec<Isolation>,
    pub applied: Vec<AppliedMixer>,
    pub latest: Option<Estimate>,
    pub estimates: u64,
    pub mixers_computed: u64,
    /// Allocation solves that ran out of the flight's budget; the last good table stayed.
    pub allocation_timeouts: u64,
    pub uplink: UplinkStats,
    pub link: LinkStatus,
    pub telemetry: TelemetryHealth,
}

/// Runs the bridge until `stop` turns true; returns the final report.
pub async fn run_bridge(
    cfg: BridgeConfig,
    stop: watch::Receiver<bool>,
    report_tx: watch::Sender<BridgeReport>,
) -> anyhow::Result<BridgeReport> {
    run_bridge_logged(cfg, None, stop, report_tx).await
}

/// [`run_bridge`] with the estimator also feeding an estimate log (`run::estimate_log`); the
/// log's task ends when the bridge does.
pub async fn run_bridge_logged(
    cfg: BridgeConfig,
    estimate_log: Option<EstimateLogHandle>,
    mut stop: watch::Receiver<bool>,
    report_tx: watch::Sender<BridgeReport>,
) -> anyhow::Result<BridgeReport> {
    let target = cfg.link.target_system;
    let connected = connect_and_check(StartupConfig {
        link: cfg.link,
        telemetry: cfg.telemetry,
        requirements: cfg.requirements,
        connect_timeout: CONNECT_TIMEOUT,
        sample_capacity: 1024,
    })
    .await?;
    let (link, link_task) = (connected.link, connected.link_task);
    let (samples_rx, telemetry_health, telemetry_task) = (
        connected.samples,
        connected.telemetry_health,
        connected.telemetry_task,
    );
    let _ = link.try_send(statustext(
        MavSeverity::MAV_SEVERITY_INFO,
        if cfg.shadow {
            "NFFT: bridge up (shadow)"
        } else {
            "NFFT: bridge up"
        },
    ));
    let pipeline = Pipeline::new(
        &cfg.vehicle,
        cfg.estimator.clone(),
        cfg.pipeline.in_flight(),
    )?;
    let nominal = *pipeline.nominal_table();

    let (mixer_tx, mixer_rx) = watch::channel::<Option<MixerCommand>>(None);
    let (ff_tx, ff_rx) = watch::channel::<Option<[f32; 3]>>(None);
    let (clock_tx, clock_rx) = watch::channel::<u64>(0);
    let (est_report_tx, mut est_report_rx) = watch::channel(EstimatorReport::default());
    let estimator_task = tokio::spawn(estimator_task(
        pipeline,
        samples_rx,
        link.clone(),
        mixer_tx,
        ff_tx,
        clock_tx,
        est_report_tx,
        estimate_log,
        nominal,
    ));
    let (up_report_tx, mut up_report_rx) = watch::channel(UplinkReport::default());
    let uplink_task = (!cfg.shadow).then(|| {
        tokio::spawn(uplink_task(
            Uplink::new(cfg.uplink),
            link.clone(),
            target,
            nominal,
            mixer_rx,
            ff_rx,
            clock_rx,
            stop.clone(),
            up_report_tx,
        ))
    });

    let mut link_status = link.status();
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    let build =
        |e: &EstimatorReport, u: &UplinkReport, l: &LinkStatus, t: &TelemetryHealth| BridgeReport {
            events: e.events.clone(),
            isolations: e.isolations.clone(),
            applied: u.applied.clone(),
            latest: e.latest,
            estimates: e.estimates,
            mixers_computed: e.mixers,
            allocation_timeouts: e.allocation_timeouts,
            uplink: u.stats,
            link: l.clone(),
            telemetry: t.clone(),
        };
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = est_report_rx.changed() => {}
            _ = up_report_rx.changed() => {}
            r = stop.changed() => { if r.is_err() || *stop.borrow() { break; } }
        }
        let r = build(
            &est_report_rx.borrow(),
            &up_report_rx.borrow(),
            &link_status.borrow_and_update(),
            &telemetry_health.borrow(),
        );
        let _ = report_tx.send(r);
    }
    if let Some(t) = uplink_task {
        // The uplink task restores the nominal mixer on stop, bounded; give it that long.
        let _ = tokio::time::timeout(Duration::from_secs(3), t).await;
    }
    estimator_task.abort();
    telemetry_task.abort();
    let r = build(
        &est_report_rx.borrow(),
        &up_report_rx.borrow(),
        &link_status.borrow(),
        &telemetry_health.borrow(),
    );
    drop(link);
    let _ = tokio::time::timeout(Duration::from_secs(1), link_task).await;
    Ok(r)
}

#[derive(Clone, Debug, Default)]
struct EstimatorReport {
    events: Vec<IdentificationEvent>,
    isolations: Vec<Isolation>,
    latest: Option<Estimate>,
    estimates: u64,
    mixers: u64,
    allocation_timeouts: u64,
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
    report_tx: watch::Sender<EstimatorReport>,
    log: Option<EstimateLogHandle>,
    nominal: FactorTable,
) {
    let mut report = EstimatorReport::default();
    let mut new_events = Vec::new();
    let mut isolated: Option<usize> = None;
    let mut last_publish = Instant::now();
    let mut recorder = RowRecorder::starting_with(nominal);
    let mut was_exciting = false;
    while let Some(s) = samples.recv().await {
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
                let _ = link.try_send(statustext(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    &format!("NFFT: {axis} no longer controllable, dropped"),
                ));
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
    let _ = report_tx.send(report);
}

#[derive(Clone, Debug, Default)]
struct UplinkReport {
    applied: Vec<AppliedMixer>,
    stats: UplinkStats,
}

#[allow(clippy::too_many_arguments)]
async fn uplink_task(
    mut uplink: Uplink,
    link: LinkHandle,
    target_system: u8,
    nominal: FactorTable,
    mut mixer_rx: watch::Receiver<Option<MixerCommand>>,
    mut ff_rx: watch::Receiver<Option<[f32; 3]>>,
    clock_rx: watch::Receiver<u64>,
    mut stop: watch::Receiver<bool>,
    report_tx: watch::Sender<UplinkReport>,
) {
    // The Lua mixer script listens on the autopilot's component.
    const TARGET_COMPONENT: u8 = 1;
    let mut clock = UplinkClock::new(Instant::now());
    let vehicle_ms = |rx: &watch::Receiver<u64>| Some(*rx.borrow()).filter(|t| *t > 0);
    let mut inbound = link.subscribe();
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut report = UplinkReport::default();
    let mut last_applied: Option<FactorTable> = None;
    let mut stopping: Option<Instant> = None;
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
                                uplink.on_reply(clock.now_ms(vehicle_ms(&clock_rx), Instant::now()), &msg);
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
        }
        let now = clock.now_ms(vehicle_ms(&clock_rx), Instant::now());
        while let Some(frame) = uplink.poll(now) {
            if let Ok(msg) = tunnel::wrap(frame, target_system, TARGET_COMPONENT) {
                let _ = link.try_send(msg);
            }
        }
        let applied = uplink.applied_table().copied();
        if applied != last_applied {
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
                    time_boot_ms: *clock_rx.borrow(),
                    nominal: is_nominal,
                    table,
                });
            }
            last_applied = applied;
        }
        report.stats = uplink.stats();
        let _ = report_tx.send(report.clone());
        if let Some(since) = stopping {
            let back_to_nominal =
                report.applied.last().is_some_and(|a| a.nominal) || report.applied.is_empty();
            if back_to_nominal || since.elapsed() > Duration::from_secs(2) {
                return;
            }
        }
    }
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
