//! The sender: which frame goes out next, when, and what the acks mean.
//!
//! ArduPilot's `mavlink:init` queue holds at most 25 messages (a burst of 40 into the script's
//! 25-deep queue loses 15), so frames are paced (one per `pace_ms`) with a bounded number in flight. The mixer
//! and feed-forward are *state*, not commands: the sender always sends the latest wanted
//! state and retries until an ack says it is applied. Rows-only patches name the table they
//! modify (`base_seq`), and are only built against a table the flight controller acked.
//!
//! Plain synchronous struct, clock injected (`now_ms`): the bridge's uplink task and the tests
//! drive the same code. Nothing is allocated per call.

use super::frame::MAX_FRAME;
use super::message::{kind, AckStatus, EtaReport, Health, Message, MixerUpdate};
use super::ChannelError;
use crate::model::FactorTable;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UplinkConfig {
    /// At most one frame per this many ms (20 ms = 50 Hz).
    pub pace_ms: u64,
    /// An unacked frame is given up (and its content re-sent if still wanted) after this.
    pub ack_timeout_ms: u64,
    /// At most this many unacked frames at once (well under ArduPilot's queue of 25).
    pub max_in_flight: usize,
    /// Send a heartbeat when nothing else went out for this long (the script's watchdog
    /// defaults to 500 ms).
    pub heartbeat_ms: u64,
    /// Re-send an unchanged feed-forward this often, so a lost frame does not leave it stale.
    pub ff_refresh_ms: u64,
    /// No reply for this long: the link is down and the script has reverted to nominal.
    pub link_timeout_ms: u64,
    /// Attempts for a command (inject, revert) before it is reported failed.
    pub command_attempts: u8,
    /// Largest feed-forward per NED axis, m/s²: the script's NFFT_FF_MAX. A larger value would
    /// be rejected there, and with it the mixer frame it rides in, so it is refused here.
    pub max_accel_mss: f32,
}

impl Default for UplinkConfig {
    fn default() -> Self {
        UplinkConfig {
            pace_ms: 20,
            ack_timeout_ms: 150,
            max_in_flight: 4,
            heartbeat_ms: 100,
            ff_refresh_ms: 200,
            link_timeout_ms: 1000,
            command_attempts: 5,
            max_accel_mss: super::message::DEFAULT_MAX_ACCEL_MSS,
        }
    }
}

/// Counters and the last word from the flight controller.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UplinkStats {
    pub frames_sent: u64,
    pub acks_applied: u64,
    pub acks_rejected: u64,
    pub ack_timeouts: u64,
    pub unmatched_acks: u64,
    pub commands_failed: u64,
    /// The last rejection: (frame type, status).
    pub last_reject: Option<(u8, AckStatus)>,
    /// The outcome of the last command (inject/revert), once acked.
    pub last_command_result: Option<(u8, AckStatus)>,
    pub remote_health: Option<Health>,
}

// Boxing the big variant would allocate per frame; the window is a fixed array instead.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
enum Sent {
    /// `table` is what the flight controller will hold if it applies the frame.
    Mixer {
        table: FactorTable,
        wanted: FactorTable,
    },
    FeedForward,
    Estimate,
    Command,
    Heartbeat,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct InFlight {
    seq: u8,
    sent_ms: u64,
    what: Sent,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Command {
    msg: Message,
    attempts: u8,
    in_flight: bool,
}

const WINDOW: usize = 16;

pub struct Uplink {
    cfg: UplinkConfig,
    next_seq: u8,
    wanted_table: Option<FactorTable>,
    wanted_ff: Option<[f32; 3]>,
    ff_dirty: bool,
    last_ff_ms: Option<u64>,
    /// η̂ for the pilot's eyes, sent once per change after the mixer it belongs to.
    wanted_estimate: Option<EtaReport>,
    estimate_dirty: bool,
    /// The script acked an estimate `unknown type` (it predates them): none are sent again.
    estimate_unsupported: bool,
    /// (seq of the applied mixer frame, table as applied, table as wanted when sent).
    applied: Option<(u8, FactorTable, FactorTable)>,
    /// The script said it flies its nominal mixer (revert acked, or health state 0).
    remote_nominal: bool,
    in_flight: [Option<InFlight>; WINDOW],
    command: Option<Command>,
    last_tx_ms: Option<u64>,
    last_rx_ms: Option<u64>,
    stats: UplinkStats,
    out: [u8; MAX_FRAME],
}

impl Uplink {
    /// Starts the frame sequence at `first_seq` rather than 0. The script accepts a frame only
    /// 1..127 ahead of the last one it took, and forgets that one only when its watchdog trips,
    /// which needs a frame of ours to have been applied first; a short-lived sender (`nfft
    /// inject`) may leave it holding our last sequence, so the next process must not begin
    /// where this one did.
    pub fn starting_at(cfg: UplinkConfig, first_seq: u8) -> Uplink {
        Uplink {
            next_seq: first_seq,
            ..Uplink::new(cfg)
        }
    }

    /// The sequence the next frame will carry.
    pub fn next_seq(&self) -> u8 {
        self.next_seq
    }

    pub fn new(cfg: UplinkConfig) -> Uplink {
        Uplink {
            cfg: UplinkConfig {
                max_in_flight: cfg.max_in_flight.clamp(1, WINDOW),
                ..cfg
            },
            next_seq: 0,
            wanted_table: None,
            wanted_ff: None,
            ff_dirty: false,
            last_ff_ms: None,
            wanted_estimate: None,
            estimate_dirty: false,
            estimate_unsupported: false,
            applied: None,
            remote_nominal: false,
            in_flight: [None; WINDOW],
            command: None,
            last_tx_ms: None,
            last_rx_ms: None,
            stats: UplinkStats::default(),
            out: [0; MAX_FRAME],
        }
    }

    pub fn stats(&self) -> UplinkStats {
        self.stats
    }

    /// The table the flight controller acked as applied, if any (quantised as it holds it).
    pub fn applied_table(&self) -> Option<&FactorTable> {
        self.applied.as_ref().map(|(_, t, _)| t)
    }

    /// True once the script has said it flies its nominal mixer (a revert acked, or a health
    /// report with mixer state 0) and no table was applied since.
    pub fn vehicle_on_nominal(&self) -> bool {
        self.remote_nominal && self.applied.is_none()
    }

    /// True while replies keep coming.
    pub fn link_up(&self, now_ms: u64) -> bool {
        self.last_rx_ms
            .is_some_and(|t| now_ms.saturating_sub(t) < self.cfg.link_timeout_ms)
    }

    /// Wants this mixer table on the vehicle. Non-finite or out-of-range tables are refused
    /// here, before anything is sent.
    pub fn set_table(&mut self, table: &FactorTable) -> Result<(), ChannelError> {
        // Validate by encoding once; nothing is kept from it.
        let mut scratch = [0u8; MAX_FRAME];
        Message::Mixer(MixerUpdate::full(table, None)).encode(0, &mut scratch)?;
        self.wanted_table = Some(*table);
        Ok(())
    }

    /// Wants this NED acceleration offset (m/s²) applied through the position controller.
    pub fn set_feedforward(&mut self, accel_ned_mss: [f32; 3]) -> Result<(), ChannelError> {
        if accel_ned_mss.iter().any(|v| !v.is_finite()) {
            return Err(ChannelError::NotFinite {
                what: "feed-forward",
            });
        }
        if let Some(&v) = accel_ned_mss
            .iter()
            .find(|v| v.abs() > self.cfg.max_accel_mss)
        {
            return Err(ChannelError::AccelOutOfRange {
                value: v,
                max: self.cfg.max_accel_mss,
            });
        }
        if self.wanted_ff != Some(accel_ned_mss) {
            self.ff_dirty = true;
        }
        self.wanted_ff = Some(accel_ned_mss);
        Ok(())
    }

    /// The η̂ the wanted table was built for, for the script to announce, publish and log. It
    /// goes out after any mixer frame that is due, so it never delays one.
    pub fn set_estimate(&mut self, estimate: EtaReport) {
        if self.wanted_estimate != Some(estimate) {
            self.estimate_dirty = true;
        }
        self.wanted_estimate = Some(estimate);
    }

    /// Back to the nominal mixer, no feed-forward: sent as a command and retried until acked.
    pub fn revert(&mut self) {
        self.wanted_table = None;
        self.wanted_ff = None;
        self.command = Some(Command {
            msg: Message::Revert,
            attempts: 0,
            in_flight: false,
        });
    }

    /// Asks the failure-injection script to force `motor` (1-based) for `duration_ms`.
    pub fn inject(
        &mut self,
        motor: u8,
        effectiveness: f32,
        duration_ms: u16,
    ) -> Result<(), ChannelError> {
        if !effectiveness.is_finite() {
            return Err(ChannelError::NotFinite {
                what: "effectiveness",
            });
        }
        self.command = Some(Command {
            msg: Message::Inject {
                motor,
                effectiveness,
                duration_ms,
            },
            attempts: 0,
            in_flight: false,
        });
        Ok(())
    }

    /// Handles one decoded frame from the flight controller.
    pub fn on_reply(&mut self, now_ms: u64, msg: &Message) {
        self.last_rx_ms = Some(now_ms);
        match *msg {
            Message::Ack {
                seq,
                kind: k,
                status,
            } => {
                let Some(slot) = self
                    .in_flight
                    .iter_mut()
                    .find(|s| s.is_some_and(|f| f.seq == seq))
                else {
                    self.stats.unmatched_acks += 1;
                    return;
                };
                let flight = slot.take().expect("slot matched above");
                let status = AckStatus::from_u8(status).unwrap_or(AckStatus::ApplyFailed);
                if status == AckStatus::Applied {
                    self.stats.acks_applied += 1;
                } else {
                    self.stats.acks_rejected += 1;
                    self.stats.last_reject = Some((k, status));
                }
                match flight.what {
                    Sent::Mixer { table, wanted } => match status {
                        AckStatus::Applied => {
                            self.applied = Some((seq, table, wanted));
                            self.remote_nominal = false;
                        }
                        // The script no longer holds the base we patched: next time, send it all.
                        _ => self.applied = None,
                    },
                    Sent::FeedForward if status != AckStatus::Applied => self.ff_dirty = true,
                    Sent::Estimate => match status {
                        AckStatus::Applied => {}
                        AckStatus::UnknownType => self.estimate_unsupported = true,
                        _ => self.estimate_dirty = true,
                    },
                    Sent::Command => {
                        if let Some(c) = self.command {
                            if c.msg == Message::Revert && status == AckStatus::Applied {
                                self.applied = None;
                                self.remote_nominal = true;
                            }
                        }
                        self.stats.last_command_result = Some((k, status));
                        self.command = None;
                    }
                    _ => {}
                }
            }
            Message::Health(h) => {
                if h.mixer_state == 0 {
                    // The script flies nominal (after a watchdog trip, our acked base is gone).
                    self.applied = None;
                    self.remote_nominal = true;
                }
                self.stats.remote_health = Some(h);
            }
            _ => {}
        }
    }

    fn expire(&mut self, now_ms: u64) {
        for slot in self.in_flight.iter_mut() {
            if let Some(f) = *slot {
                if now_ms.saturating_sub(f.sent_ms) >= self.cfg.ack_timeout_ms {
                    *slot = None;
                    self.stats.ack_timeouts += 1;
                    match f.what {
                        Sent::FeedForward => self.ff_dirty = true,
                        Sent::Estimate => self.estimate_dirty = true,
                        Sent::Command => {
                            if let Some(c) = self.command.as_mut() {
                                c.in_flight = false;
                            }
                        }
                        _ => {}
                    }
                }
            }
        }
        if !self.link_up(now_ms) && self.last_rx_ms.is_some() {
            self.applied = None;
        }
    }

    fn mixer_in_flight(&self) -> bool {
        self.in_flight.iter().any(|s| {
            matches!(
                s,
                Some(InFlight {
                    what: Sent::Mixer { .. },
                    ..
                })
            )
        })
    }

    /// The next frame to transmit at `now_ms`, if pacing allows one. The slice lives until the
    /// next call.
    pub fn poll(&mut self, now_ms: u64) -> Option<&[u8]> {
        self.expire(now_ms);
        if self
            .last_tx_ms
            .is_some_and(|t| now_ms.saturating_sub(t) < self.cfg.pace_ms)
        {
            return None;
        }
        if self.in_flight.iter().filter(|s| s.is_some()).count() >= self.cfg.max_in_flight {
            return None;
        }
        let (msg, what) = self.choose(now_ms)?;
        let seq = self.next_seq;
        // Everything reaching here was validated when it was wanted; a failure is a bug.
        let n = match msg.encode(seq, &mut self.out) {
            Ok(n) => n,
            Err(_) => return None,
        };
        self.next_seq = self.next_seq.wrapping_add(1);
        if let Some(slot) = self.in_flight.iter_mut().find(|s| s.is_none()) {
            *slot = Some(InFlight {
                seq,
                sent_ms: now_ms,
                what,
            });
        }
        self.last_tx_ms = Some(now_ms);
        self.stats.frames_sent += 1;
        Some(&self.out[..n])
    }

    fn choose(&mut self, now_ms: u64) -> Option<(Message, Sent)> {
        if let Some(c) = self.command.as_mut() {
            if !c.in_flight {
                if c.attempts >= self.cfg.command_attempts {
                    self.stats.commands_failed += 1;
                    self.stats.last_command_result = Some((c.msg.kind(), AckStatus::Busy));
                    self.command = None;
                } else {
                    c.attempts += 1;
                    c.in_flight = true;
                    return Some((c.msg, Sent::Command));
                }
            }
        }
        if let Some(want) = self.wanted_table {
            let up_to_date = self.applied.is_some_and(|(_, _, wanted)| wanted == want);
            if !up_to_date && !self.mixer_in_flight() {
                let ff = self.wanted_ff;
                let update = match self.applied {
                    Some((base, _, wanted)) => MixerUpdate::patch(base, &wanted, &want, ff)
                        .filter(|p| p.row_count() < want.len())
                        .unwrap_or_else(|| MixerUpdate::full(&want, ff)),
                    None => MixerUpdate::full(&want, ff),
                };
                let base = self.applied.map(|(_, t, _)| t).unwrap_or(want);
                let table = as_received(&update).apply_to(&base);
                if ff.is_some() {
                    self.ff_dirty = false;
                    self.last_ff_ms = Some(now_ms);
                }
                return Some((
                    Message::Mixer(update),
                    Sent::Mixer {
                        table,
                        wanted: want,
                    },
                ));
            }
        }
        if let Some(e) = self.wanted_estimate {
            let in_flight = self.in_flight.iter().any(|s| {
                matches!(
                    s,
                    Some(InFlight {
                        what: Sent::Estimate,
                        ..
                    })
                )
            });
            if self.estimate_dirty && !self.estimate_unsupported && !in_flight {
                self.estimate_dirty = false;
                return Some((Message::Eta(e), Sent::Estimate));
            }
        }
        if let Some(ff) = self.wanted_ff {
            let due = self
                .last_ff_ms
                .is_none_or(|t| now_ms.saturating_sub(t) >= self.cfg.ff_refresh_ms);
            if self.ff_dirty || due {
                self.ff_dirty = false;
                self.last_ff_ms = Some(now_ms);
                return Some((
                    Message::FeedForward { accel_ned_mss: ff },
                    Sent::FeedForward,
                ));
            }
        }
        if self
            .last_tx_ms
            .is_none_or(|t| now_ms.saturating_sub(t) >= self.cfg.heartbeat_ms)
        {
            return Some((Message::Heartbeat, Sent::Heartbeat));
        }
        None
    }
}

/// The update as the flight controller will decode it, after the 12-bit packing.
pub fn as_received(update: &MixerUpdate) -> MixerUpdate {
    let mut buf = [0u8; MAX_FRAME];
    let Ok(n) = Message::Mixer(*update).encode(0, &mut buf) else {
        return *update;
    };
    match super::decode(&buf[..n]) {
        Ok((_, Message::Mixer(m))) => m,
        _ => *update,
    }
}

/// The table as the flight controller will hold it after the 12-bit packing.
pub fn quantised(table: &FactorTable) -> FactorTable {
    as_received(&MixerUpdate::full(table, None)).apply_to(table)
}

/// Frame type names for logs and the CLI.
pub fn kind_name(k: u8) -> &'static str {
    match k {
        kind::MIXER => "mixer",
        kind::FEEDFORWARD => "feedforward",
        kind::INJECT => "inject",
        kind::HEARTBEAT => "heartbeat",
        kind::REVERT => "revert",
        kind::ETA => "eta",
        kind::ACK => "ack",
        kind::HEALTH => "health",
        _ => "unknown",
    }
}
