//! The link task: owns the transport, the frame decoder and the tlog writer. One task reads and
//! writes; everyone else holds a cheap [`LinkHandle`] (bounded outbound queue, inbound
//! broadcast, status watch). It reconnects with backoff when the transport ends, errors, or the
//! vehicle's HEARTBEAT stops (mavlink's UDP never reports a dead peer; STACK.md).

use std::path::PathBuf;
use std::time::Duration;

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavMessage, MavSeverity};
use mavlink::MavHeader;
use tokio::sync::{broadcast, mpsc, watch};
use tokio::task::JoinHandle;
use tokio::time::{interval, timeout, Instant, MissedTickBehavior};

use super::address::LinkAddress;
use super::frame::{FrameCounters, FrameDecoder, FrameEncoder, Signing};
use super::messages;
use super::source::{SourceFilter, SourceRule, Verdict};
use super::tlog_writer::{unix_time_us, TlogWriteError, TlogWriter};
use super::transport::{Received, Transport};

/// MAV_COMP_ID_ONBOARD_COMPUTER: the component id ArduPilot expects of a companion.
pub const ONBOARD_COMPUTER_COMPONENT: u8 = 191;

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error(transparent)]
    Tlog(#[from] TlogWriteError),
    #[error("the link task has stopped")]
    Closed,
    #[error("outbound queue full ({capacity} frames): the link cannot keep up")]
    QueueFull { capacity: usize },
}

#[derive(Debug, Clone)]
pub struct LinkConfig {
    pub address: LinkAddress,
    /// Ours. A companion shares the vehicle's system id and uses its own component id.
    pub system_id: u8,
    pub component_id: u8,
    /// The vehicle's system id; frames from any other system are ignored and counted.
    pub target_system: u8,
    pub heartbeat_period: Duration,
    /// No vehicle HEARTBEAT for this long means the link is lost.
    pub watchdog_timeout: Duration,
    pub backoff_initial: Duration,
    pub backoff_max: Duration,
    /// Bound on one open attempt (a TCP connect, or a tcpin waiting for its peer).
    pub open_timeout: Duration,
    pub tlog: Option<PathBuf>,
    pub inbound_capacity: usize,
    pub outbound_capacity: usize,
    /// MAVLink 2 signing, off by default (ArduPilot: MAV_SIGNING / `signing setup` in MAVProxy).
    pub signing: Option<Signing>,
}

impl LinkConfig {
    pub fn new(address: LinkAddress) -> Self {
        Self {
            address,
            system_id: 1,
            component_id: ONBOARD_COMPUTER_COMPONENT,
            target_system: 1,
            heartbeat_period: Duration::from_secs(1),
            watchdog_timeout: Duration::from_secs(3),
            backoff_initial: Duration::from_millis(250),
            backoff_max: Duration::from_secs(2),
            open_timeout: Duration::from_secs(5),
            tlog: None,
            inbound_capacity: 2048,
            outbound_capacity: 64,
            signing: None,
        }
    }
}

/// One good frame from the vehicle, stamped on arrival with host time (µs since the Unix
/// epoch, the same clock a .tlog records, so replay and live see the same stamps).
#[derive(Debug, Clone)]
pub struct Inbound {
    pub host_time_us: u64,
    pub header: MavHeader,
    pub message: MavMessage,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LinkState {
    #[default]
    Connecting,
    /// Transport open, no vehicle HEARTBEAT yet.
    WaitingForHeartbeat,
    Connected,
    /// Was connected; the transport ended or the vehicle went quiet. Reconnecting.
    Lost,
    Closed,
}

#[derive(Debug, Clone, Default)]
pub struct LinkStatus {
    pub state: LinkState,
    /// Transport opens so far (1 after the first connect).
    pub opens: u32,
    /// Times the link went from Connected to Lost.
    pub losses: u32,
    pub counters: FrameCounters,
    pub vehicle_heartbeats: u64,
    /// The autopilot's component id, learnt from its HEARTBEAT (commands go there).
    pub vehicle_component: Option<u8>,
    pub frames_sent: u64,
    /// Frames dropped because nobody could be sent to (udpin before the first datagram,
    /// or while reconnecting).
    pub frames_unsent: u64,
    pub last_error: Option<String>,
    /// Datagrams dropped unframed because they did not come from the vehicle (`source.rs`):
    /// udpout, from anyone but the address we send to; udpin, from anyone but the locked peer,
    /// and from everyone before a vehicle HEARTBEAT chose one.
    pub foreign_source: u64,
    /// tcpin: clients that connected while the vehicle was served, closed at once.
    pub refused_connections: u64,
    /// Where the vehicle talks from (udpin: the locked source; none before the lock).
    pub peer: Option<std::net::SocketAddr>,
    /// udpin: times the vehicle was found at a different source after a loss.
    pub peer_switches: u32,
}

/// Cheap to clone; the link task stops when every handle is dropped.
#[derive(Clone)]
pub struct LinkHandle {
    outbound: mpsc::Sender<MavMessage>,
    inbound: broadcast::Sender<Inbound>,
    status: watch::Receiver<LinkStatus>,
    capacity: usize,
}

impl LinkHandle {
    /// A receiver of every good frame from the vehicle from now on. A receiver that falls
    /// more than `inbound_capacity` frames behind gets `Lagged(n)` and must count it.
    pub fn subscribe(&self) -> broadcast::Receiver<Inbound> {
        self.inbound.subscribe()
    }

    /// Queue a message; waits while the bounded queue is full.
    pub async fn send(&self, message: MavMessage) -> Result<(), LinkError> {
        self.outbound
            .send(message)
            .await
            .map_err(|_| LinkError::Closed)
    }

    /// Queue a message without waiting (for callers that must never block).
    pub fn try_send(&self, message: MavMessage) -> Result<(), LinkError> {
        self.outbound.try_send(message).map_err(|e| match e {
            mpsc::error::TrySendError::Full(_) => LinkError::QueueFull {
                capacity: self.capacity,
            },
            mpsc::error::TrySendError::Closed(_) => LinkError::Closed,
        })
    }

    pub fn status(&self) -> watch::Receiver<LinkStatus> {
        self.status.clone()
    }

    /// Waits until the vehicle's HEARTBEAT has been seen, up to `limit`.
    pub async fn wait_connected(&self, limit: Duration) -> bool {
        let mut status = self.status.clone();
        timeout(limit, status.wait_for(|s| s.state == LinkState::Connected))
            .await
            .is_ok_and(|r| r.is_ok())
    }
}

/// Starts the link task on the current runtime.
pub fn spawn(config: LinkConfig) -> Result<(LinkHandle, JoinHandle<()>), LinkError> {
    let (handle, pending) = prepare(config)?;
    Ok((handle, pending.start()))
}

/// Builds the link without starting it, so receivers can subscribe before the first frame.
pub fn prepare(config: LinkConfig) -> Result<(LinkHandle, PendingLink), LinkError> {
    let tlog = config.tlog.as_deref().map(TlogWriter::create).transpose()?;
    let (out_tx, out_rx) = mpsc::channel(config.outbound_capacity);
    let (in_tx, _) = broadcast::channel(config.inbound_capacity);
    let (status_tx, status_rx) = watch::channel(LinkStatus::default());
    let handle = LinkHandle {
        outbound: out_tx,
        inbound: in_tx.clone(),
        status: status_rx,
        capacity: config.outbound_capacity,
    };
    let mut decoder = FrameDecoder::new(Some(config.target_system));
    decoder.ignore_own(config.system_id, config.component_id);
    decoder.set_signing(config.signing.clone());
    let mut encoder = FrameEncoder::new(config.system_id, config.component_id);
    encoder.set_signing(config.signing.clone());
    let actor = LinkActor {
        encoder,
        config,
        decoder,
        tlog,
        inbound: in_tx,
        outbound: out_rx,
        status_tx,
        status: LinkStatus::default(),
        lost_since: None,
        restore_text: None,
        last_peer: None,
    };
    Ok((handle, PendingLink(actor)))
}

/// A link built by [`prepare`], not yet running.
pub struct PendingLink(LinkActor);

impl PendingLink {
    pub fn start(self) -> JoinHandle<()> {
        tokio::spawn(self.0.run())
    }
}

struct LinkActor {
    config: LinkConfig,
    decoder: FrameDecoder,
    encoder: FrameEncoder,
    tlog: Option<TlogWriter>,
    inbound: broadcast::Sender<Inbound>,
    outbound: mpsc::Receiver<MavMessage>,
    status_tx: watch::Sender<LinkStatus>,
    status: LinkStatus,
    /// When the link was lost, while it is; used to tell the GCS how long it was gone.
    lost_since: Option<Instant>,
    /// A STATUSTEXT to send once the vehicle is back.
    restore_text: Option<String>,
    /// The source the vehicle last talked from, to report a change after a loss.
    last_peer: Option<std::net::SocketAddr>,
}

/// Why one connection ended.
enum Ended {
    /// Every handle is gone: stop.
    Shutdown,
    Lost(String),
}

impl LinkActor {
    async fn run(mut self) {
        let mut backoff = self.config.backoff_initial;
        loop {
            self.set_state(LinkState::Connecting);
            let opened = match self.open_draining().await {
                Some(r) => r,
                None => break,
            };
            let transport = match opened {
                Ok(Ok(t)) => t,
                Ok(Err(e)) => {
                    self.status.last_error = Some(format!("open {}: {e}", self.config.address));
                    tracing::warn!("link: cannot open {}: {e}", self.config.address);
                    if self.wait_backoff(&mut backoff).await {
                        break;
                    }
                    continue;
                }
                Err(_) => {
                    self.status.last_error =
                        Some(format!("open {}: timed out", self.config.address));
                    if self.wait_backoff(&mut backoff).await {
                        break;
                    }
                    continue;
                }
            };
            self.status.opens += 1;
            self.decoder.reset();
            self.set_state(LinkState::WaitingForHeartbeat);
            tracing::info!("link: opened {}", self.config.address);
            match self.serve(transport, &mut backoff).await {
                Ended::Shutdown => break,
                Ended::Lost(why) => {
                    tracing::warn!("link lost ({}): {why}", self.config.address);
                    if self.status.state == LinkState::Connected {
                        self.status.losses += 1;
                        self.lost_since = Some(Instant::now());
                    }
                    self.status.last_error = Some(why);
                    self.set_state(LinkState::Lost);
                    if self.wait_backoff(&mut backoff).await {
                        break;
                    }
                }
            }
        }
        if let Some(t) = self.tlog.as_mut() {
            let _ = t.flush();
        }
        self.set_state(LinkState::Closed);
    }

    /// Opens the transport (bounded by `open_timeout`) while dropping, and counting, what is
    /// queued meanwhile, so senders never wait on a link that is not there. `None`: shut down.
    async fn open_draining(
        &mut self,
    ) -> Option<Result<std::io::Result<Transport>, tokio::time::error::Elapsed>> {
        let open = timeout(
            self.config.open_timeout,
            Transport::open(&self.config.address),
        );
        tokio::pin!(open);
        loop {
            tokio::select! {
                r = &mut open => return Some(r),
                m = self.outbound.recv() => match m {
                    None => return None,
                    Some(_) => self.status.frames_unsent += 1,
                },
            }
        }
    }

    /// Sleeps out the backoff (dropping, and counting, what is queued meanwhile). Returns true
    /// when the link should shut down.
    async fn wait_backoff(&mut self, backoff: &mut Duration) -> bool {
        let until = Instant::now() + *backoff;
        *backoff = (*backoff * 2).min(self.config.backoff_max);
        loop {
            tokio::select! {
                _ = tokio::time::sleep_until(until) => return false,
                m = self.outbound.recv() => match m {
                    None => return true,
                    Some(_) => self.status.frames_unsent += 1,
                },
            }
        }
    }

    async fn serve(&mut self, mut transport: Transport, backoff: &mut Duration) -> Ended {
        let mut read_buf = vec![0u8; 65536];
        let mut sources = match &transport {
            Transport::Udp { peer, .. } => Some(SourceFilter::new(
                peer.map_or(SourceRule::FirstHeartbeat, SourceRule::Fixed),
                self.config.target_system,
                self.config
                    .signing
                    .as_ref()
                    .is_some_and(Signing::refuses_unsigned),
            )),
            _ => None,
        };
        let foreign_before = self.status.foreign_source;
        self.status.peer = transport.peer();
        let mut heartbeat = interval(self.config.heartbeat_period);
        heartbeat.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut tick = interval(Duration::from_millis(100));
        tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        // The watchdog runs from the open: a peer that never speaks is as lost as one that stopped.
        let mut last_vehicle_heartbeat = Instant::now();
        loop {
            tokio::select! {
                r = transport.read(&mut read_buf) => match r {
                    Ok(Received::Stream(0)) => return Ended::Lost("peer closed the stream".into()),
                    Ok(Received::RefusedConnection(from)) => {
                        self.status.refused_connections += 1;
                        eprintln!(
                            "nfft: link: refused a second connection from {from} to {}: the vehicle at {} is served",
                            self.config.address,
                            transport.peer().map_or("?".into(), |p| p.to_string())
                        );
                    }
                    Ok(received) => {
                        let (n, verdict) = match (received, sources.as_mut()) {
                            (Received::Datagram(n, from), Some(f)) => (n, f.admit(from, &read_buf[..n])),
                            (Received::Datagram(n, _) | Received::Stream(n), _) => (n, Verdict::Accept),
                            (Received::RefusedConnection(_), _) => unreachable!("matched above"),
                        };
                        if verdict == Verdict::Foreign {
                            self.status.foreign_source =
                                foreign_before + sources.as_ref().map_or(0, SourceFilter::foreign);
                            continue;
                        }
                        if let Verdict::Locked { peer } = verdict {
                            // Before the frames go out: whoever sees Connected sees the peer.
                            transport.set_peer(Some(peer));
                            self.status.peer = Some(peer);
                        }
                        let saw_heartbeat = self.take_bytes(&read_buf[..n]);
                        if saw_heartbeat {
                            last_vehicle_heartbeat = Instant::now();
                            *backoff = self.config.backoff_initial;
                        }
                        if let Verdict::Locked { peer } = verdict {
                            if saw_heartbeat {
                                self.locked_on(peer);
                            } else if let Some(f) = sources.as_mut() {
                                // The probe passed a HEARTBEAT our decoder refused (its signature).
                                f.unlock();
                                transport.set_peer(None);
                                self.status.peer = None;
                                self.status.foreign_source = foreign_before + f.foreign();
                            }
                        }
                        if let Some(text) = self.restore_text.take() {
                            tracing::warn!("{text}");
                            let msg = messages::statustext(MavSeverity::MAV_SEVERITY_WARNING, &text);
                            if let Err(e) = self.write(&mut transport, &msg).await {
                                if transport.is_fatal(&e) {
                                    return Ended::Lost(format!("write: {e}"));
                                }
                            }
                        }
                    }
                    Err(e) if transport.is_fatal(&e) => return Ended::Lost(format!("read: {e}")),
                    Err(e) => tracing::debug!("link: read: {e}"),
                },
                m = self.outbound.recv() => match m {
                    None => return Ended::Shutdown,
                    Some(msg) => {
                        if let Err(e) = self.write(&mut transport, &msg).await {
                            if transport.is_fatal(&e) {
                                return Ended::Lost(format!("write: {e}"));
                            }
                        }
                    }
                },
                _ = heartbeat.tick() => {
                    if let Err(e) = self.write(&mut transport, &messages::heartbeat()).await {
                        if transport.is_fatal(&e) {
                            return Ended::Lost(format!("write: {e}"));
                        }
                    }
                },
                _ = tick.tick() => {
                    if let Some(t) = self.tlog.as_mut() {
                        if let Err(e) = t.flush() {
                            tracing::warn!("{e}");
                        }
                    }
                    self.publish();
                    let quiet = last_vehicle_heartbeat.elapsed();
                    if quiet > self.config.watchdog_timeout {
                        return Ended::Lost(format!(
                            "no HEARTBEAT from system {} for {:.1} s",
                            self.config.target_system,
                            quiet.as_secs_f64()
                        ));
                    }
                },
            }
        }
    }

    /// Frames `bytes` and fans the frames out. Returns whether a vehicle HEARTBEAT was among them.
    fn take_bytes(&mut self, mut bytes: &[u8]) -> bool {
        let host_time_us = unix_time_us();
        let mut saw_heartbeat = false;
        while !bytes.is_empty() {
            let n = self.decoder.push(bytes);
            bytes = &bytes[n..];
            while let Some(frame) = self.decoder.next_frame() {
                if let Some(t) = self.tlog.as_mut() {
                    if let Err(e) = t.write_frame(host_time_us, frame.raw_bytes()) {
                        tracing::warn!("{e}");
                    }
                }
                if let MavMessage::HEARTBEAT(hb) = &frame.message {
                    if hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID {
                        saw_heartbeat = true;
                        self.status.vehicle_heartbeats += 1;
                        self.status.vehicle_component = Some(frame.header.component_id);
                    }
                }
                // No receivers is fine (nobody subscribed yet); the frame is simply not wanted.
                let _ = self.inbound.send(Inbound {
                    host_time_us,
                    header: frame.header,
                    message: frame.message,
                });
            }
        }
        self.status.counters = self.decoder.counters();
        if saw_heartbeat && self.status.state != LinkState::Connected {
            tracing::info!(
                "link: vehicle system {} is talking",
                self.config.target_system
            );
            if let Some(since) = self.lost_since.take() {
                // A lost link cannot carry the news; its return can (ArduPilot forwards a
                // companion's STATUSTEXT to the GCS).
                self.restore_text = Some(format!(
                    "nfft: link back after {:.1} s",
                    since.elapsed().as_secs_f64()
                ));
            }
            self.set_state(LinkState::Connected);
        }
        saw_heartbeat
    }

    /// udpin found its vehicle: say so when it is not where it was before the loss.
    fn locked_on(&mut self, peer: std::net::SocketAddr) {
        self.status.peer = Some(peer);
        match self.last_peer.replace(peer) {
            Some(old) if old != peer => {
                self.status.peer_switches += 1;
                // No tracing subscriber is installed: an operator must see this, so stderr.
                eprintln!(
                    "nfft: link: the vehicle now talks from {peer}, no longer from {old} (it went quiet and the link was lost first)"
                );
            }
            _ => tracing::info!("link: vehicle at {peer}"),
        }
        self.publish();
    }

    async fn write(
        &mut self,
        transport: &mut Transport,
        message: &MavMessage,
    ) -> std::io::Result<()> {
        let bytes = self.encoder.encode(message);
        // A serial port whose other end stopped reading must not stall the link forever.
        match timeout(Duration::from_secs(1), transport.write_frame(bytes)).await {
            Ok(Ok(true)) => {
                self.status.frames_sent += 1;
                if let Some(t) = self.tlog.as_mut() {
                    if let Err(e) = t.write_frame(unix_time_us(), bytes) {
                        tracing::warn!("{e}");
                    }
                }
                Ok(())
            }
            Ok(Ok(false)) => {
                self.status.frames_unsent += 1;
                Ok(())
            }
            Ok(Err(e)) => {
                self.status.frames_unsent += 1;
                Err(e)
            }
            Err(_) => {
                self.status.frames_unsent += 1;
                Err(std::io::Error::new(
                    std::io::ErrorKind::TimedOut,
                    "write blocked for 1 s",
                ))
            }
        }
    }

    fn set_state(&mut self, state: LinkState) {
        self.status.state = state;
        self.publish();
    }

    fn publish(&mut self) {
        let status = self.status.clone();
        self.status_tx.send_replace(status);
    }
}
