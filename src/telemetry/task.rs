//! The telemetry task: link frames in, samples out through a bounded channel, stream health
//! out through a watch. It (re)requests the streams each time the link (re)connects, since a
//! rebooted flight controller forgets them.

use std::time::Duration;

use tokio::sync::broadcast::error::RecvError;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;

use super::ingest::{IngestCounters, Sample, TelemetryIngest};
use super::plausible::SampleLimits;
use super::rate::{RateMonitor, SlowStream};
use super::request::{request_streams, RequestTarget, StreamGrant};
use super::streams::{Stream, StreamMonitor, StreamProblem};
use crate::link::tlog_writer::unix_time_us;
use crate::link::{LinkHandle, LinkState};

#[derive(Debug, Clone)]
pub struct TelemetryConfig {
    pub target_system: u8,
    /// Used until the vehicle's HEARTBEAT names its component.
    pub target_component: u8,
    pub rate_hz: f64,
    pub streams: Vec<Stream>,
    pub stale_after: Duration,
    pub ack_timeout: Duration,
    pub ack_tries: u32,
    /// Send SET_MESSAGE_INTERVAL on each connect (off for a peer that streams by itself).
    pub request_streams: bool,
    /// What a sample may carry; the bridge adds the vehicle's motor PWM range once its
    /// parameters are read.
    pub limits: SampleLimits,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        Self {
            target_system: 1,
            target_component: 1,
            rate_hz: 200.0,
            streams: super::streams::ALL_STREAMS.to_vec(),
            stale_after: Duration::from_millis(500),
            ack_timeout: Duration::from_millis(500),
            ack_tries: 3,
            request_streams: true,
            limits: SampleLimits::default(),
        }
    }
}

#[derive(Debug, Clone, Default)]
pub struct TelemetryHealth {
    /// Streams that are stale or missing now; empty when all is well.
    pub problems: Vec<StreamProblem>,
    pub counters: IngestCounters,
    /// Frames the telemetry task missed because it fell behind the link (should stay 0).
    pub lagged_frames: u64,
    /// What the vehicle granted at the latest connect.
    pub grants: Vec<StreamGrant>,
    /// The latest request failure, said in full.
    pub request_error: Option<String>,
    /// Streams arriving below 3/4 of their granted rate (vehicle clock, `rate.rs`).
    pub slow_streams: Vec<SlowStream>,
}

/// Spawns the task. Samples go to `samples`; when that receiver is dropped the task ends.
pub fn spawn_telemetry(
    link: &LinkHandle,
    config: TelemetryConfig,
    samples: mpsc::Sender<Sample>,
) -> (watch::Receiver<TelemetryHealth>, JoinHandle<()>) {
    let (health_tx, health_rx) = watch::channel(TelemetryHealth::default());
    let link = link.clone();
    let handle = tokio::spawn(run(link, config, samples, health_tx));
    (health_rx, handle)
}

/// Slow streams are asked for again at most this often.
const RE_REQUEST_EVERY: Duration = Duration::from_secs(2);

type GrantResult = Result<Vec<StreamGrant>, String>;

/// Asks for the streams off the telemetry loop (the acks take round trips); the grants come
/// back on `tx`.
fn spawn_stream_request(
    config: &TelemetryConfig,
    link: &LinkHandle,
    vehicle_component: Option<u8>,
    tx: &mpsc::Sender<GrantResult>,
) {
    let target = RequestTarget {
        system: config.target_system,
        component: vehicle_component.unwrap_or(config.target_component),
        ack_timeout: config.ack_timeout,
        tries: config.ack_tries,
    };
    let (link, streams, rate, tx) = (
        link.clone(),
        config.streams.clone(),
        config.rate_hz,
        tx.clone(),
    );
    tokio::spawn(async move {
        let r = request_streams(&link, target, &streams, rate).await;
        let _ = tx.send(r.map_err(|e| e.to_string())).await;
    });
}

async fn run(
    link: LinkHandle,
    config: TelemetryConfig,
    samples: mpsc::Sender<Sample>,
    health_tx: watch::Sender<TelemetryHealth>,
) {
    let mut inbound = link.subscribe();
    let mut status = link.status();
    let mut ingest = TelemetryIngest::with_limits(
        StreamMonitor::new(
            &config.streams,
            unix_time_us(),
            config.stale_after.as_micros() as u64,
        ),
        config.limits,
    );
    let mut lagged = 0u64;
    let mut rates = RateMonitor::default();
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    let mut last_problems: Vec<StreamProblem> = Vec::new();
    let mut requested_for_open = 0u32;
    let mut last_rerequest: Option<std::time::Instant> = None;
    let (grant_tx, mut grant_rx) = mpsc::channel::<GrantResult>(2);
    loop {
        tokio::select! {
            r = inbound.recv() => match r {
                Ok(frame) => {
                    if let Some(sample) = ingest.step(frame.host_time_us, &frame.message) {
                        let id = mavlink::Message::message_id(&frame.message);
                        if let Some(changed) = rates.observe(id, sample.time_boot_us) {
                            let slow: Vec<SlowStream> = rates.slow().collect();
                            for s in slow.iter().filter(|_| changed) {
                                tracing::warn!("telemetry: {s}: the estimator runs on fewer samples");
                                // The operator hears it too (issue 6: status on every change).
                                let _ = link.try_send(crate::link::messages::statustext(
                                    mavlink::dialects::ardupilotmega::MavSeverity::MAV_SEVERITY_WARNING,
                                    &format!("NFFT: {s}"),
                                ));
                            }
                            if changed && slow.is_empty() {
                                tracing::info!("telemetry: every stream at its granted rate");
                            }
                            // A ground station or router on the same link may ask for its own
                            // rates (MAVProxy's REQUEST_DATA_STREAM at --streamrate 4 thinned
                            // the bridge's streams to 4 Hz bursts on SITL): ask again, at most
                            // every RE_REQUEST_EVERY.
                            let due = last_rerequest.is_none_or(|t| t.elapsed() >= RE_REQUEST_EVERY);
                            if changed && !slow.is_empty() && config.request_streams && due {
                                last_rerequest = Some(std::time::Instant::now());
                                let component = status.borrow().vehicle_component;
                                spawn_stream_request(&config, &link, component, &grant_tx);
                            }
                            health_tx.send_modify(|h| h.slow_streams = slow);
                        }
                        if samples.send(sample).await.is_err() {
                            return;
                        }
                    }
                }
                Err(RecvError::Lagged(n)) => lagged += n,
                Err(RecvError::Closed) => return,
            },
            changed = status.changed() => {
                if changed.is_err() {
                    return;
                }
                let s = status.borrow_and_update().clone();
                if s.state == LinkState::Connected && s.opens != requested_for_open {
                    requested_for_open = s.opens;
                    ingest.monitor_mut().restart(unix_time_us());
                    if config.request_streams {
                        spawn_stream_request(&config, &link, s.vehicle_component, &grant_tx);
                    }
                }
            },
            Some(result) = grant_rx.recv() => {
                health_tx.send_modify(|h| match result {
                    Ok(grants) => {
                        tracing::info!("telemetry: {} streams granted", grants.len());
                        rates.set_grants(&grants);
                        h.grants = grants;
                        h.request_error = None;
                    }
                    Err(e) => {
                        tracing::error!("telemetry: {e}");
                        h.request_error = Some(e);
                    }
                });
            },
            _ = tick.tick() => {
                if samples.is_closed() {
                    return;
                }
                let problems: Vec<StreamProblem> =
                    ingest.monitor().problems(unix_time_us()).collect();
                let names = |p: &[StreamProblem]| p.iter().map(|p| p.stream).collect::<Vec<_>>();
                if names(&problems) != names(&last_problems) {
                    for p in &problems {
                        tracing::warn!("telemetry: {p}");
                    }
                    if problems.is_empty() {
                        tracing::info!("telemetry: all streams fresh");
                    }
                }
                last_problems.clone_from(&problems);
                health_tx.send_modify(|h| {
                    h.problems = problems;
                    h.counters = ingest.counters();
                    h.lagged_frames = lagged;
                });
            },
        }
    }
}
