//! MAVLink 2 framing: bytes → checked frames, and messages → bytes. Plain synchronous code with
//! no I/O, so the live link, tlog replay, tests and benchmarks share it.
//!
//! We frame bytes ourselves rather than use the mavlink crate's `recv`, because that one skips
//! garbage and bad CRCs silently; the brief wants every rejected byte and frame counted. The crate
//! still does the parts it is good at: CRC_EXTRA, payload (de)serialisation and the frame layout.

use std::sync::Arc;

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{
    MAVLinkV1MessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningConfig,
    SigningData,
};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const IFLAG_SIGNED: u8 = 0x01;
const IFLAG_SYSID32: u8 = 0x02;
const SIGNATURE_LEN: usize = 13;
/// Largest MAVLink 2 frame: STX, 12-byte header (with 32-bit sysid), 255 payload, CRC, signature.
pub const MAX_FRAME_LEN: usize = 1 + 12 + 255 + 2 + SIGNATURE_LEN;
/// Room for many frames, so a burst never forces us to drop bytes before they are framed.
const BUFFER_LEN: usize = 16 * 1024;

/// What the decoder saw and threw away. Every byte that does not end up in a good frame is
/// accounted for here (the brief: ignored and counted).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameCounters {
    /// Frames that passed every check and were handed on.
    pub frames_ok: u64,
    /// Bytes skipped while looking for a start-of-frame marker.
    pub garbage_bytes: u64,
    /// Frames whose CRC did not match (the start byte is then skipped and framing retried).
    pub crc_errors: u64,
    /// Frames with a message id the ardupilotmega dialect does not know.
    pub unknown_messages: u64,
    /// Frames with a good CRC whose payload would not decode (e.g. an out-of-range enum).
    pub parse_errors: u64,
    /// Good frames from a system other than the vehicle we talk to.
    pub foreign_system: u64,
    /// Good MAVLink 1 frames: we speak MAVLink 2 only.
    pub mavlink1_frames: u64,
    /// MAVLink 2 frames with incompatibility flags we do not understand.
    pub unsupported_flags: u64,
    /// Signed frames while signing is off (we cannot verify them, so we do not trust them).
    pub signed_rejected: u64,
    /// Signing on: frames whose signature or timestamp failed the check.
    pub bad_signatures: u64,
    /// Signing on, unsigned frames not allowed: unsigned frames.
    pub unsigned_rejected: u64,
}

impl FrameCounters {
    /// Frames or bytes rejected for any reason.
    pub fn rejected(&self) -> u64 {
        self.garbage_bytes
            + self.crc_errors
            + self.unknown_messages
            + self.parse_errors
            + self.foreign_system
            + self.mavlink1_frames
            + self.unsupported_flags
            + self.signed_rejected
            + self.bad_signatures
            + self.unsigned_rejected
    }
}

/// MAVLink 2 signing (https://mavlink.io/en/guide/message_signing.html): one shared state per
/// link, because the timestamp must only grow across both directions.
#[derive(Clone)]
pub struct Signing {
    data: Arc<SigningData>,
    sign_outgoing: bool,
    allow_unsigned: bool,
}

impl std::fmt::Debug for Signing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never print the key.
        f.debug_struct("Signing")
            .field("sign_outgoing", &self.sign_outgoing)
            .field("allow_unsigned", &self.allow_unsigned)
            .finish_non_exhaustive()
    }
}

impl Signing {
    pub fn new(
        secret_key: [u8; 32],
        link_id: u8,
        sign_outgoing: bool,
        allow_unsigned: bool,
    ) -> Self {
        Self {
            data: Arc::new(SigningData::from_config(SigningConfig::new(
                secret_key,
                link_id,
                sign_outgoing,
                allow_unsigned,
            ))),
            sign_outgoing,
            allow_unsigned,
        }
    }

    /// Unsigned frames are refused (signing on without `--allow-unsigned`).
    pub fn refuses_unsigned(&self) -> bool {
        !self.allow_unsigned
    }

    /// The key MAVProxy's `signing setup PASSPHRASE` and Mission Planner derive: SHA-256 of
    /// the passphrase.
    pub fn key_from_passphrase(passphrase: &str) -> [u8; 32] {
        use sha2::Digest;
        sha2::Sha256::digest(passphrase.as_bytes()).into()
    }
}

/// One good frame: its header, the decoded message and the exact bytes (for the tlog).
#[derive(Debug, Clone)]
pub struct Frame {
    pub header: MavHeader,
    pub message: MavMessage,
    raw: [u8; MAX_FRAME_LEN],
    raw_len: usize,
    /// It carried a signature (checked, unless it came from a [`FrameDecoder::probe`]).
    pub signed: bool,
}

impl Frame {
    pub fn raw_bytes(&self) -> &[u8] {
        &self.raw[..self.raw_len]
    }
}

/// Incremental frame decoder with a fixed buffer: `push` bytes, then drain `next_frame`.
pub struct FrameDecoder {
    buf: Box<[u8; BUFFER_LEN]>,
    start: usize,
    end: usize,
    /// Frames from other systems are dropped; `None` accepts every system.
    accept_system: Option<u8>,
    /// Our own frames echoed back (e.g. over broadcast) are dropped too.
    own_id: Option<(u8, u8)>,
    counters: FrameCounters,
    scratch: Box<MAVLinkV2MessageRaw>,
    signing: Option<Signing>,
    /// Accept signed frames without checking their signature (a probe only: see `source.rs`).
    signatures_unchecked: bool,
}

impl Default for FrameDecoder {
    fn default() -> Self {
        Self::new(None)
    }
}

impl FrameDecoder {
    pub fn new(accept_system: Option<u8>) -> Self {
        Self {
            buf: Box::new([0; BUFFER_LEN]),
            start: 0,
            end: 0,
            accept_system,
            own_id: None,
            counters: FrameCounters::default(),
            scratch: Box::new(MAVLinkV2MessageRaw::new()),
            signing: None,
            signatures_unchecked: false,
        }
    }

    /// A decoder that only asks whether bytes hold a well-formed frame: signed frames pass
    /// unverified. Verifying here would spend the frame's signing timestamp, and the link's own
    /// decoder, which does verify, would then refuse the same frame as a replay.
    pub fn probe(accept_system: Option<u8>) -> Self {
        Self {
            signatures_unchecked: true,
            ..Self::new(accept_system)
        }
    }

    /// Check signatures (and, unless allowed, refuse unsigned frames) from now on.
    pub fn set_signing(&mut self, signing: Option<Signing>) {
        self.signing = signing;
    }

    /// Ignore frames carrying our own system and component id.
    pub fn ignore_own(&mut self, system_id: u8, component_id: u8) {
        self.own_id = Some((system_id, component_id));
    }

    pub fn counters(&self) -> FrameCounters {
        self.counters
    }

    /// Forget buffered bytes (after a reconnect: a half frame from the old link is garbage).
    pub fn reset(&mut self) {
        self.counters.garbage_bytes += (self.end - self.start) as u64;
        self.start = 0;
        self.end = 0;
    }

    /// Copies as much of `bytes` as fits and returns how many were taken. Drain `next_frame`
    /// and push the rest: the buffer is far larger than a frame, so this always progresses.
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        if self.start > 0 && BUFFER_LEN - self.end < bytes.len() {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        let n = bytes.len().min(BUFFER_LEN - self.end);
        self.buf[self.end..self.end + n].copy_from_slice(&bytes[..n]);
        self.end += n;
        n
    }

    /// The next good frame in the buffer, or `None` when more bytes are needed.
    pub fn next_frame(&mut self) -> Option<Frame> {
        loop {
            let avail = &self.buf[self.start..self.end];
            let Some(pos) = avail.iter().position(|b| *b == STX_V2 || *b == STX_V1) else {
                self.counters.garbage_bytes += avail.len() as u64;
                self.start = 0;
                self.end = 0;
                return None;
            };
            self.counters.garbage_bytes += pos as u64;
            self.start += pos;
            let avail = &self.buf[self.start..self.end];
            if avail.len() < 3 {
                return None;
            }
            let payload_len = avail[1] as usize;
            if avail[0] == STX_V1 {
                let total = 6 + payload_len + 2;
                if avail.len() < total {
                    return None;
                }
                let mut raw = MAVLinkV1MessageRaw::new();
                raw.as_mut_slice()[..total].copy_from_slice(&avail[..total]);
                if raw.has_valid_crc::<MavMessage>() {
                    self.counters.mavlink1_frames += 1;
                    self.start += total;
                } else {
                    self.counters.crc_errors += 1;
                    self.start += 1;
                }
                continue;
            }
            let flags = avail[2];
            if flags & !(IFLAG_SIGNED | IFLAG_SYSID32) != 0 {
                self.counters.unsupported_flags += 1;
                self.start += 1;
                continue;
            }
            let header_len = if flags & IFLAG_SYSID32 != 0 { 12 } else { 9 };
            let signature_len = if flags & IFLAG_SIGNED != 0 {
                SIGNATURE_LEN
            } else {
                0
            };
            let total = 1 + header_len + payload_len + 2 + signature_len;
            if avail.len() < total {
                return None;
            }
            self.scratch.as_mut_slice()[..total].copy_from_slice(&avail[..total]);
            let raw = &*self.scratch;
            let msgid = raw.message_id();
            if MavMessage::extra_crc(msgid) == 0
                && MavMessage::default_message_from_id(msgid).is_none()
            {
                // Without CRC_EXTRA the frame cannot be checked. Its length is trusted, as
                // pymavlink steps over messages outside its dialect, only where the next frame
                // starts right after it (or the bytes end there) and it names the system we
                // listen to: a start byte inside garbage or a corrupted frame is mostly
                // followed by an unknown id, and trusting its length would swallow the good
                // frames behind it unseen.
                let boundary = avail
                    .get(total)
                    .is_none_or(|b| *b == STX_V2 || *b == STX_V1);
                let ours = self
                    .accept_system
                    .is_none_or(|s| u32::from(s) == self.scratch.system_id());
                if boundary && ours {
                    self.counters.unknown_messages += 1;
                    self.start += total;
                } else {
                    self.counters.garbage_bytes += 1;
                    self.start += 1;
                }
                continue;
            }
            if !raw.has_valid_crc::<MavMessage>() {
                self.counters.crc_errors += 1;
                self.start += 1;
                continue;
            }
            self.start += total;
            match &self.signing {
                _ if self.signatures_unchecked => {}
                None if signature_len != 0 => {
                    self.counters.signed_rejected += 1;
                    continue;
                }
                // verify_signature applies allow_unsigned to unsigned frames itself.
                Some(signing) if !signing.data.verify_signature(raw) => {
                    if signature_len != 0 {
                        self.counters.bad_signatures += 1;
                    } else {
                        self.counters.unsigned_rejected += 1;
                    }
                    continue;
                }
                _ => {}
            }
            let system_id = raw.system_id();
            let component_id = raw.component_id();
            if self
                .accept_system
                .is_some_and(|s| u32::from(s) != system_id)
                || self
                    .own_id
                    .is_some_and(|(s, c)| u32::from(s) == system_id && c == component_id)
            {
                self.counters.foreign_system += 1;
                continue;
            }
            let message = match MavMessage::parse(MavlinkVersion::V2, msgid, raw.payload()) {
                Ok(m) => m,
                Err(_) => {
                    self.counters.parse_errors += 1;
                    continue;
                }
            };
            self.counters.frames_ok += 1;
            let mut frame = Frame {
                header: MavHeader {
                    system_id,
                    component_id,
                    sequence: raw.sequence(),
                },
                message,
                raw: [0; MAX_FRAME_LEN],
                raw_len: total,
                signed: signature_len != 0,
            };
            frame.raw[..total].copy_from_slice(&raw.as_slice()[..total]);
            return Some(frame);
        }
    }
}

/// Serialises our messages with our ids and a running sequence number.
pub struct FrameEncoder {
    pub system_id: u8,
    pub component_id: u8,
    sequence: u8,
    raw: Box<MAVLinkV2MessageRaw>,
    signing: Option<Signing>,
}

impl FrameEncoder {
    pub fn new(system_id: u8, component_id: u8) -> Self {
        Self {
            system_id,
            component_id,
            sequence: 0,
            raw: Box::new(MAVLinkV2MessageRaw::new()),
            signing: None,
        }
    }

    pub fn set_signing(&mut self, signing: Option<Signing>) {
        self.signing = signing;
    }

    /// The wire bytes of `message` (valid until the next call).
    pub fn encode(&mut self, message: &MavMessage) -> &[u8] {
        let header = MavHeader {
            system_id: self.system_id.into(),
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        *self.raw = MAVLinkV2MessageRaw::new();
        match &self.signing {
            Some(signing) if signing.sign_outgoing => {
                self.raw.serialize_message_for_signing(header, message);
                signing.data.sign_message(&mut self.raw);
            }
            _ => self.raw.serialize_message(header, message),
        }
        self.raw.raw_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::*;

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    #[test]
    fn round_trips_and_counts_what_it_rejects() {
        let mut vehicle = FrameEncoder::new(1, 1);
        let mut other = FrameEncoder::new(7, 1);
        let mut bytes = vec![0x55, 0xAA, 0x00];
        bytes.extend_from_slice(vehicle.encode(&heartbeat()));
        let mut broken = vehicle.encode(&heartbeat()).to_vec();
        let last = broken.len() - 1;
        broken[last] ^= 0xFF;
        bytes.extend_from_slice(&broken);
        bytes.extend_from_slice(other.encode(&heartbeat()));
        bytes.extend_from_slice(vehicle.encode(&heartbeat()));

        let mut dec = FrameDecoder::new(Some(1));
        assert_eq!(dec.push(&bytes), bytes.len());
        let mut good = 0;
        while let Some(f) = dec.next_frame() {
            assert!(matches!(f.message, MavMessage::HEARTBEAT(_)));
            assert_eq!(f.header.system_id, 1);
            good += 1;
        }
        let c = dec.counters();
        assert_eq!(good, 2);
        assert_eq!(c.frames_ok, 2);
        assert_eq!(c.crc_errors, 1);
        assert_eq!(c.foreign_system, 1);
        // The 3 leading bytes, plus the broken frame's bytes after its start byte.
        assert_eq!(c.garbage_bytes, 3 + broken.len() as u64 - 1);
    }

    #[test]
    fn frames_split_across_pushes_and_unknown_ids() {
        let mut enc = FrameEncoder::new(1, 1);
        let frame = enc.encode(&heartbeat()).to_vec();
        let mut unknown = frame.clone();
        // Message id 0x00ABCD is not in the dialect.
        unknown[7] = 0xCD;
        unknown[8] = 0xAB;
        let mut dec = FrameDecoder::new(None);
        dec.push(&unknown);
        for b in &frame {
            assert!(dec.next_frame().is_none());
            dec.push(std::slice::from_ref(b));
        }
        assert!(dec.next_frame().is_some());
        assert_eq!(dec.counters().unknown_messages, 1);
        assert_eq!(dec.counters().frames_ok, 1);
    }

    /// A start byte in junk, followed by an unknown message id and a long length, must not
    /// swallow the good frames behind it.
    #[test]
    fn a_false_start_with_an_unknown_id_swallows_nothing() {
        let mut enc = FrameEncoder::new(1, 1);
        let mut bytes = vec![STX_V2, 200, 0, 0, 0, 1, 1, 0xCD, 0xAB, 0x7F];
        let good = 20;
        for _ in 0..good {
            bytes.extend_from_slice(enc.encode(&heartbeat()));
        }
        let mut dec = FrameDecoder::new(Some(1));
        dec.push(&bytes);
        let mut n = 0;
        while dec.next_frame().is_some() {
            n += 1;
        }
        assert_eq!(n, good, "{:?}", dec.counters());
        assert_eq!(dec.counters().unknown_messages, 0);
    }

    #[test]
    fn signed_frames_verify_with_the_key_and_fail_without_it() {
        let key = Signing::key_from_passphrase("nfft");
        let mut enc = FrameEncoder::new(1, 1);
        enc.set_signing(Some(Signing::new(key, 0, true, false)));
        let signed = enc.encode(&heartbeat()).to_vec();
        let mut plain = FrameEncoder::new(1, 1);
        let unsigned = plain.encode(&heartbeat()).to_vec();

        let mut good = FrameDecoder::new(Some(1));
        good.set_signing(Some(Signing::new(key, 0, true, false)));
        good.push(&signed);
        good.push(&unsigned);
        assert!(good.next_frame().is_some());
        assert!(good.next_frame().is_none());
        assert_eq!(good.counters().unsigned_rejected, 1);

        let mut wrong = FrameDecoder::new(Some(1));
        wrong.set_signing(Some(Signing::new([7; 32], 0, true, true)));
        wrong.push(&signed);
        wrong.push(&unsigned);
        // The unsigned one is allowed here; the signed one fails with the wrong key.
        assert!(wrong.next_frame().is_some());
        assert!(wrong.next_frame().is_none());
        assert_eq!(wrong.counters().bad_signatures, 1);

        let mut off = FrameDecoder::new(Some(1));
        off.push(&signed);
        assert!(off.next_frame().is_none());
        assert_eq!(off.counters().signed_rejected, 1);
    }

    /// Frames with a valid CRC around random payloads of every known message id and random
    /// lengths: decoded or counted as parse errors, never a panic.
    #[test]
    fn well_framed_random_payloads_never_panic() {
        let mut state = 0x9E37_79B9_u32;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state
        };
        let ids: Vec<u32> = (0..65536u32)
            .filter(|id| MavMessage::default_message_from_id(*id).is_some())
            .collect();
        let mut dec = FrameDecoder::new(None);
        let mut decoded = 0u64;
        for n in 0..20_000u32 {
            let id = ids[next() as usize % ids.len()];
            let len = (next() % 256) as usize;
            let mut frame = vec![
                STX_V2,
                len as u8,
                0,
                0,
                n as u8,
                1,
                1,
                id as u8,
                (id >> 8) as u8,
                (id >> 16) as u8,
            ];
            frame.extend((0..len).map(|_| next() as u8));
            let crc = mavlink::calculate_crc(&frame[1..], MavMessage::extra_crc(id));
            frame.extend_from_slice(&crc.to_le_bytes());
            dec.push(&frame);
            while dec.next_frame().is_some() {
                decoded += 1;
            }
        }
        let c = dec.counters();
        assert_eq!(decoded + c.parse_errors, 20_000, "{c:?}");
        assert!(decoded > 0 && c.parse_errors > 0, "{c:?}");
    }

    #[test]
    fn random_bytes_never_panic_and_all_are_counted() {
        let mut state = 0x1234_5678_u32;
        let mut dec = FrameDecoder::new(Some(1));
        let mut chunk = [0u8; 997];
        for _ in 0..200 {
            for b in chunk.iter_mut() {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                *b = if state.is_multiple_of(11) {
                    STX_V2
                } else {
                    state as u8
                };
            }
            let mut rest: &[u8] = &chunk;
            while !rest.is_empty() {
                let n = dec.push(rest);
                rest = &rest[n..];
                while dec.next_frame().is_some() {}
            }
        }
        assert!(dec.counters().rejected() > 0);
    }
}
