//! Which datagrams the link takes: only its vehicle's. Plain synchronous code with no I/O, so
//! the link task and the tests call it alike.
//!
//! - udpout: the peer is the address we send to; a datagram from anywhere else is foreign.
//! - udpin: nobody is known at first. The first source whose datagram holds a good HEARTBEAT
//!   (CRC-good, decodes, from the target system, a real autopilot, signed when signing is
//!   required) becomes the peer, and everything from any other source is foreign from then
//!   on. The lock lasts as long as the open transport: a new peer can only be chosen after
//!   the link was lost and reopened, never while the vehicle is still talking.
//!
//! Foreign datagrams are dropped before framing, so they cannot put bytes into the decoder's
//! stream (a forged half frame would otherwise join the vehicle's next datagram).

use std::net::SocketAddr;

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavMessage};

use super::frame::FrameDecoder;

/// What to do with one datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// From the peer: frame it.
    Accept,
    /// The first vehicle HEARTBEAT on this transport: `from` is the peer from now on. Frame it.
    Locked { peer: SocketAddr },
    /// From someone else (or, on udpin, from anyone before a vehicle HEARTBEAT): dropped.
    Foreign,
}

/// How the peer is known.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceRule {
    /// udpout: the address we send to.
    Fixed(SocketAddr),
    /// udpin: the first source of a vehicle HEARTBEAT.
    FirstHeartbeat,
}

pub struct SourceFilter {
    rule: SourceRule,
    peer: Option<SocketAddr>,
    target_system: u8,
    /// Signing on and unsigned frames refused: an unsigned HEARTBEAT cannot choose the peer.
    require_signed: bool,
    /// Reused for every probe, so a flood before the lock allocates nothing.
    probe: FrameDecoder,
    foreign: u64,
}

impl SourceFilter {
    pub fn new(rule: SourceRule, target_system: u8, require_signed: bool) -> Self {
        Self {
            rule,
            peer: match rule {
                SourceRule::Fixed(a) => Some(a),
                SourceRule::FirstHeartbeat => None,
            },
            target_system,
            require_signed,
            probe: FrameDecoder::probe(Some(target_system)),
            foreign: 0,
        }
    }

    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// Datagrams dropped as foreign so far.
    pub fn foreign(&self) -> u64 {
        self.foreign
    }

    pub fn admit(&mut self, from: SocketAddr, datagram: &[u8]) -> Verdict {
        match self.peer {
            Some(p) if p == from => Verdict::Accept,
            Some(_) => {
                self.foreign += 1;
                Verdict::Foreign
            }
            None => {
                if self.holds_vehicle_heartbeat(datagram) {
                    self.peer = Some(from);
                    Verdict::Locked { peer: from }
                } else {
                    self.foreign += 1;
                    Verdict::Foreign
                }
            }
        }
    }

    /// The link's own decoder (which verifies signatures) found no vehicle HEARTBEAT in the
    /// datagram that locked: undo the lock, and count the datagram as foreign.
    pub fn unlock(&mut self) {
        if self.rule == SourceRule::FirstHeartbeat && self.peer.is_some() {
            self.peer = None;
            self.foreign += 1;
        }
    }

    fn holds_vehicle_heartbeat(&mut self, datagram: &[u8]) -> bool {
        self.probe.reset();
        let mut rest = datagram;
        while !rest.is_empty() {
            let n = self.probe.push(rest);
            rest = &rest[n..];
            while let Some(frame) = self.probe.next_frame() {
                if let MavMessage::HEARTBEAT(hb) = &frame.message {
                    // Ground stations and companions send MAV_AUTOPILOT_INVALID.
                    if hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
                        && frame.header.system_id == u32::from(self.target_system)
                        && (frame.signed || !self.require_signed)
                    {
                        return true;
                    }
                }
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::frame::{FrameEncoder, Signing};
    use mavlink::dialects::ardupilotmega::*;

    fn heartbeat(autopilot: MavAutopilot) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_OCTOROTOR,
            autopilot,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    #[test]
    fn udpin_locks_on_the_first_vehicle_heartbeat_only() {
        let mut f = SourceFilter::new(SourceRule::FirstHeartbeat, 1, false);
        let vehicle_hb = FrameEncoder::new(1, 1)
            .encode(&heartbeat(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA))
            .to_vec();
        let gcs_hb = FrameEncoder::new(1, 190)
            .encode(&heartbeat(MavAutopilot::MAV_AUTOPILOT_INVALID))
            .to_vec();
        let other_system = FrameEncoder::new(2, 1)
            .encode(&heartbeat(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA))
            .to_vec();
        let mut bad_crc = vehicle_hb.clone();
        *bad_crc.last_mut().unwrap() ^= 1;
        // Nothing of these chooses a peer: empty, junk, a GCS, another system, a bad CRC.
        for d in [&[][..], &[0xFD, 1, 2][..], &gcs_hb, &other_system, &bad_crc] {
            assert_eq!(f.admit(addr(9000), d), Verdict::Foreign);
        }
        assert_eq!(f.peer(), None);
        assert_eq!(f.foreign(), 5);
        assert_eq!(
            f.admit(addr(5760), &vehicle_hb),
            Verdict::Locked { peer: addr(5760) }
        );
        assert_eq!(f.admit(addr(5760), &[1, 2, 3]), Verdict::Accept);
        // Another vehicle HEARTBEAT from elsewhere does not move the lock.
        assert_eq!(f.admit(addr(9000), &vehicle_hb), Verdict::Foreign);
        assert_eq!(f.peer(), Some(addr(5760)));
        assert_eq!(f.foreign(), 6);
    }

    #[test]
    fn udpout_accepts_its_peer_only() {
        let mut f = SourceFilter::new(SourceRule::Fixed(addr(14550)), 1, false);
        assert_eq!(f.admit(addr(14550), &[]), Verdict::Accept);
        assert_eq!(f.admit(addr(14551), &[1]), Verdict::Foreign);
        assert_eq!(
            f.admit(SocketAddr::from(([127, 0, 0, 2], 14550)), &[1]),
            Verdict::Foreign
        );
        f.unlock();
        assert_eq!(f.peer(), Some(addr(14550)), "a fixed peer never unlocks");
    }

    #[test]
    fn with_signing_required_an_unsigned_heartbeat_cannot_lock() {
        let key = Signing::key_from_passphrase("lock");
        let mut f = SourceFilter::new(SourceRule::FirstHeartbeat, 1, true);
        let hb = heartbeat(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        let unsigned = FrameEncoder::new(1, 1).encode(&hb).to_vec();
        assert_eq!(f.admit(addr(1), &unsigned), Verdict::Foreign);
        let mut signer = FrameEncoder::new(1, 1);
        signer.set_signing(Some(Signing::new(key, 0, true, false)));
        let signed = signer.encode(&hb).to_vec();
        assert_eq!(f.admit(addr(2), &signed), Verdict::Locked { peer: addr(2) });
        // The link's decoder refused the signature: the lock is undone.
        f.unlock();
        assert_eq!(f.peer(), None);
        assert_eq!(f.foreign(), 2);
    }
}
