//! The frame channel as the bridge's own .tlog recorded it, put on the vehicle's clock: each
//! TUNNEL frame takes the vehicle time of the telemetry the bridge received just before it.

use std::path::Path;

use mavlink::dialects::ardupilotmega::MavMessage;
use nfft::channel::message::kind;
use nfft::channel::{decode, tunnel, Health, Message};
use nfft::link::tlog::Tlog;

#[derive(Clone, Copy, Debug)]
pub struct Ack {
    pub t_ms: u64,
    /// Sequence and type of the frame it answers.
    pub seq: u8,
    pub kind: u8,
    pub status: u8,
}

#[derive(Clone, Copy, Debug)]
pub struct Sent {
    pub t_ms: u64,
    pub seq: u8,
    pub kind: u8,
    /// Whole-table mixer frames: the spread of the throttle column. The nominal tables give
    /// every motor the same throttle factor; a failure table takes thrust from the failed
    /// motor's opposite and gives it to its neighbours.
    pub throttle_spread: Option<f32>,
}

#[derive(Default, Debug)]
pub struct ChannelLog {
    pub acks: Vec<Ack>,
    pub sent: Vec<Sent>,
    pub health: Vec<u64>,
    /// The same health reports with what they say.
    pub health_reports: Vec<(u64, Health)>,
    /// Every feed-forward the bridge sent (alone or inside a mixer frame), NED m/s².
    pub feedforward: Vec<(u64, [f32; 3])>,
}

impl ChannelLog {
    pub fn read(path: &Path, motors: usize) -> ChannelLog {
        let Ok(tlog) = Tlog::open(path) else {
            return ChannelLog::default();
        };
        let (records, _) = tlog.decode_all();
        let mut log = ChannelLog::default();
        let mut now = 0u64;
        for r in records {
            let from_vehicle = r.header.component_id == 1;
            match &r.message {
                MavMessage::ATTITUDE_QUATERNION(a) if from_vehicle => {
                    now = now.max(u64::from(a.time_boot_ms))
                }
                MavMessage::ATTITUDE(a) if from_vehicle => now = now.max(u64::from(a.time_boot_ms)),
                MavMessage::HIGHRES_IMU(i) if from_vehicle => now = now.max(i.time_usec / 1000),
                MavMessage::LOCAL_POSITION_NED(p) if from_vehicle => {
                    now = now.max(u64::from(p.time_boot_ms))
                }
                MavMessage::TUNNEL(t) => {
                    let Ok((seq, msg)) = tunnel::unwrap(t).and_then(decode) else {
                        continue;
                    };
                    match msg {
                        Message::Ack { seq, kind, status } if from_vehicle => log.acks.push(Ack {
                            t_ms: now,
                            seq,
                            kind,
                            status,
                        }),
                        Message::Health(h) if from_vehicle => {
                            log.health.push(now);
                            log.health_reports.push((now, h));
                        }
                        other if !from_vehicle => {
                            match &other {
                                Message::FeedForward { accel_ned_mss } => {
                                    log.feedforward.push((now, *accel_ned_mss))
                                }
                                Message::Mixer(m) => {
                                    if let Some(a) = m.accel_ned_mss {
                                        log.feedforward.push((now, a));
                                    }
                                }
                                _ => {}
                            }
                            let (k, throttle_spread) = match &other {
                                Message::Mixer(m) => (
                                    kind::MIXER,
                                    m.full.then(|| {
                                        let thr = m.rows[..motors].iter().map(|r| r.throttle);
                                        thr.clone().fold(f32::MIN, f32::max)
                                            - thr.fold(f32::MAX, f32::min)
                                    }),
                                ),
                                Message::FeedForward { .. } => (kind::FEEDFORWARD, None),
                                Message::Inject { .. } => (kind::INJECT, None),
                                Message::Heartbeat => (kind::HEARTBEAT, None),
                                Message::Revert => (kind::REVERT, None),
                                _ => (0, None),
                            };
                            log.sent.push(Sent {
                                t_ms: now,
                                seq,
                                kind: k,
                                throttle_spread,
                            });
                        }
                        _ => {}
                    }
                }
                _ => {}
            }
        }
        log
    }

    /// The largest horizontal feed-forward sent in [from_ms, to_ms], m/s².
    pub fn max_horizontal_feedforward(&self, from_ms: u64, to_ms: u64) -> f32 {
        self.feedforward
            .iter()
            .filter(|(t, _)| *t >= from_ms && *t <= to_ms)
            .map(|(_, a)| a[0].hypot(a[1]))
            .fold(0.0, f32::max)
    }

    /// The first applied ack, at or after `since_ms`, of a sent frame matching `pick`.
    pub fn first_applied(&self, since_ms: u64, pick: impl Fn(&Sent) -> bool) -> Option<Ack> {
        self.acks
            .iter()
            .filter(|a| a.t_ms >= since_ms && a.status == 0)
            .find(|a| {
                self.sent
                    .iter()
                    .rev()
                    .filter(|s| s.t_ms <= a.t_ms + 1000)
                    .find(|s| s.seq == a.seq && s.kind == a.kind)
                    .is_some_and(&pick)
            })
            .copied()
    }
}
