//! Glue between the [`Uplink`] and the two transports, for the bridge's uplink task: what to
//! do with bytes from the scripting UART and with MAVLink messages from the main link.
//! Synchronous and allocation-free; the task only moves bytes and messages.

use super::frame::Deframer;
use super::uplink::Uplink;
use super::{decode, decode_raw, tunnel};
use mavlink::dialects::ardupilotmega::MavMessage;

/// Counters of replies that reached the sender, and of those that could not be decoded.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReplyStats {
    pub replies: u64,
    pub undecodable: u64,
}

/// The UART transport's receive side: cuts reply frames from the byte stream.
#[derive(Default)]
pub struct SerialReplies {
    deframer: Deframer,
    stats: ReplyStats,
}

impl SerialReplies {
    /// Hands every reply frame in `bytes` to `uplink`.
    pub fn feed(&mut self, uplink: &mut Uplink, now_ms: u64, bytes: &[u8]) {
        let stats = &mut self.stats;
        self.deframer.push(bytes, |f| match decode_raw(&f) {
            Ok((_, msg)) => {
                stats.replies += 1;
                uplink.on_reply(now_ms, &msg);
            }
            Err(_) => stats.undecodable += 1,
        });
    }

    pub fn stats(&self) -> ReplyStats {
        self.stats
    }

    pub fn deframer_stats(&self) -> super::frame::DeframerStats {
        self.deframer.stats()
    }
}

/// The TUNNEL transport's receive side: returns true if `msg` was one of our replies (so the
/// caller need not route it elsewhere).
pub fn feed_mavlink(
    uplink: &mut Uplink,
    now_ms: u64,
    msg: &MavMessage,
    stats: &mut ReplyStats,
) -> bool {
    let MavMessage::TUNNEL(t) = msg else {
        return false;
    };
    if t.payload_type as u16 != tunnel::PAYLOAD_TYPE {
        return false;
    }
    let Ok(bytes) = tunnel::unwrap(t) else {
        stats.undecodable += 1;
        return false;
    };
    match decode(bytes) {
        Ok((_, reply)) => {
            stats.replies += 1;
            uplink.on_reply(now_ms, &reply);
            true
        }
        Err(_) => {
            stats.undecodable += 1;
            false
        }
    }
}
