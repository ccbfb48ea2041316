//! The tokio task that puts a simulated vehicle behind a UDP MAVLink port, like SITL.
//!
//! Simulated time runs at `speedup` × wall time. Every peer that sends a datagram is
//! remembered and gets all traffic from then on (SITL behind MAVProxy behaves the same way to
//! each of its outputs). When all places are taken, a peer silent for `peer_timeout` gives its
//! place to the newcomer, so a long-running sim does not fill up with peers that left, while a
//! peer that only listens keeps being served as long as nobody needs its place. All vehicle timestamps are simulated time, so a bridge that works on
//! vehicle timestamps gets the same results at any speedup.

use std::net::SocketAddr;
use std::time::Duration;

use mavlink::dialects::ardupilotmega::{MavMessage, MavSeverity};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use tokio::net::UdpSocket;
use tokio::sync::watch;

use super::autopilot::Autopilot;
use super::endpoint::{Handled, SitlEndpoint};

/// The vehicle the runner drives: an autopilot that can also advance in time, and that may
/// host scripts which talk over MAVLink. It need not be `Send` (the Lua VM is not): run `serve`
/// on a current-thread runtime or a `LocalSet`.
pub trait SimulatedAutopilot: Autopilot {
    /// The physics step, s.
    fn dt_s(&self) -> f64;
    /// Advances simulated time by one physics step.
    fn step(&mut self);
    fn time_us(&self) -> u64;
    /// A message the endpoint forwards (TUNNEL frames for the Lua scripts).
    fn deliver(&mut self, _header: MavHeader, _msg: MavMessage) {}
    /// Messages and texts the vehicle's scripts produced since the last call.
    fn drain(&mut self, _messages: &mut Vec<MavMessage>, _texts: &mut Vec<(MavSeverity, String)>) {}
}

const MAX_STEPS_PER_TICK: usize = 2_000;

#[derive(Clone, Debug)]
pub struct RunnerConfig {
    pub speedup: f64,
    /// At most this many peers at once; more are refused (and counted) until one goes silent.
    pub max_peers: usize,
    /// Wall time without a datagram after which a peer may be dropped for a newcomer. A
    /// ground station sends a HEARTBEAT a second, so a few seconds of silence means it left.
    pub peer_timeout: Duration,
    /// Say on stderr when a peer is dropped or refused (`nfft sim`); quiet inside the demo.
    pub announce_peers: bool,
}

impl Default for RunnerConfig {
    fn default() -> Self {
        RunnerConfig {
            speedup: 1.0,
            max_peers: 8,
            peer_timeout: Duration::from_secs(5),
            announce_peers: false,
        }
    }
}

/// The peers served now, each with when it was last heard from.
struct Peers {
    list: Vec<(SocketAddr, tokio::time::Instant)>,
    /// The last refusal announced: one line per refused address, not one per datagram.
    last_refused: Option<(SocketAddr, tokio::time::Instant)>,
}

impl Peers {
    /// Records a datagram from `from`; false when it is refused for want of a place.
    fn heard(&mut self, from: SocketAddr, config: &RunnerConfig, stats: &mut RunnerStats) -> bool {
        let now = tokio::time::Instant::now();
        if let Some(p) = self.list.iter_mut().find(|(a, _)| *a == from) {
            p.1 = now;
            return true;
        }
        if self.list.len() >= config.max_peers {
            self.drop_silent(config);
        }
        if self.list.len() < config.max_peers {
            self.list.push((from, now));
            return true;
        }
        stats.peers_refused += 1;
        let repeat = self
            .last_refused
            .is_some_and(|(a, t)| a == from && now.duration_since(t) < Duration::from_secs(10));
        if config.announce_peers && !repeat {
            eprintln!(
                "nfft sim: refused peer {from}: already serving {} peers (a place frees when one is silent for {:.0} s)",
                config.max_peers,
                config.peer_timeout.as_secs_f64()
            );
            self.last_refused = Some((from, now));
        }
        false
    }

    fn drop_silent(&mut self, config: &RunnerConfig) {
        let now = tokio::time::Instant::now();
        self.list.retain(|(addr, last)| {
            let alive = now.duration_since(*last) < config.peer_timeout;
            if !alive && config.announce_peers {
                eprintln!(
                    "nfft sim: dropped peer {addr}: silent for {:.0} s",
                    config.peer_timeout.as_secs_f64()
                );
            }
            alive
        });
    }
}

/// What the runner saw, for the status line and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunnerStats {
    pub sim_time_s: f64,
    /// Wall seconds since serving began: with `sim_time_s`, the speed-up really reached.
    pub wall_time_s: f64,
    pub datagrams_in: u64,
    pub undecodable_in: u64,
    pub messages_out: u64,
    pub peers: usize,
    pub peers_refused: u64,
}

/// Serves `vehicle` on `socket` until `stop` turns true. Returns the final stats and the vehicle.
pub async fn serve<V: SimulatedAutopilot>(
    mut vehicle: V,
    mut endpoint: SitlEndpoint,
    socket: UdpSocket,
    config: RunnerConfig,
    mut stop: watch::Receiver<bool>,
    stats_tx: Option<watch::Sender<RunnerStats>>,
    duration_s: Option<f64>,
) -> (V, RunnerStats) {
    let mut stats = RunnerStats::default();
    let mut peers = Peers {
        list: Vec::with_capacity(config.max_peers),
        last_refused: None,
    };
    let mut out: Vec<MavMessage> = Vec::with_capacity(64);
    let mut texts: Vec<(MavSeverity, String)> = Vec::new();
    let mut wire: Vec<u8> = Vec::with_capacity(300);
    let mut rx = vec![0u8; 2048];
    let mut sequence: u8 = 0;
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let wall_start = tokio::time::Instant::now();
    let sim_start_us = vehicle.time_us();

    loop {
        tokio::select! {
            _ = tick.tick() => {}
            changed = stop.changed() => {
                if changed.is_err() || *stop.borrow() { break; }
            }
            recv = socket.recv_from(&mut rx) => {
                let Ok((n, from)) = recv else { continue };
                stats.datagrams_in += 1;
                if !peers.heard(from, &config, &mut stats) {
                    continue;
                }
                // A datagram may hold several frames; the reader skips garbage and bad CRCs.
                let mut reader = MavlinkReader::new(&rx[..n]);
                loop {
                    match reader.read_any_message::<MavMessage>() {
                        Ok((header, msg)) => {
                            if endpoint.handle(&header, &msg, &mut vehicle, &mut out) == Handled::Forward {
                                vehicle.deliver(header, msg);
                            }
                        }
                        Err(mavlink::error::MessageReadError::Io(_)) => break,
                        Err(_) => stats.undecodable_in += 1,
                    }
                }
            }
        }
        // Catch simulated time up with scaled wall time, one physics step at a time.
        let target_us =
            sim_start_us + (wall_start.elapsed().as_secs_f64() * config.speedup * 1e6) as u64;
        let step_us = (vehicle.dt_s() * 1e6).round().max(1.0) as u64;
        // Bounded per tick so a slow machine lags behind real time instead of starving the socket.
        let mut steps = 0;
        while vehicle.time_us() + step_us <= target_us && steps < MAX_STEPS_PER_TICK {
            steps += 1;
            vehicle.step();
            endpoint.poll(vehicle.time_us(), &vehicle, &mut out);
        }
        vehicle.drain(&mut out, &mut texts);
        for (severity, text) in texts.drain(..) {
            endpoint.status_text(severity, text);
        }
        for msg in out.drain(..) {
            wire.clear();
            let header = MavHeader {
                sequence,
                ..endpoint.header(sequence)
            };
            sequence = sequence.wrapping_add(1);
            if mavlink::write_versioned_msg(&mut wire, MavlinkVersion::V2, header, &msg).is_err() {
                continue;
            }
            for (peer, _) in &peers.list {
                // A vanished peer is not an error for a server: UDP has no connection to lose.
                let _ = socket.send_to(&wire, peer).await;
            }
            stats.messages_out += 1;
        }
        stats.sim_time_s = (vehicle.time_us() - sim_start_us) as f64 * 1e-6;
        stats.wall_time_s = wall_start.elapsed().as_secs_f64();
        stats.peers = peers.list.len();
        if let Some(tx) = &stats_tx {
            let _ = tx.send(stats);
        }
        if duration_s.is_some_and(|d| stats.sim_time_s >= d) {
            break;
        }
    }
    (vehicle, stats)
}
