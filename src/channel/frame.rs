//! Frame layer: start marker, version, type, sequence, length, payload, CRC-32.
//!
//! ```text
//! offset 0     1        2     3    4    5 .. 5+len   5+len .. 9+len
//!        0xFA  version  type  seq  len  payload      CRC-32 LE over bytes 1 .. 5+len
//! ```
//! The marker is outside the CRC so that a receiver hunting for sync can skip it cheaply.
//! A frame is at most [`MAX_FRAME`] = 128 bytes so that one frame fits one MAVLink TUNNEL
//! payload unchanged.

use super::crc::crc32;
use super::ChannelError;

pub const MARKER: u8 = 0xFA;
pub const VERSION: u8 = 1;
pub const HEADER_LEN: usize = 5;
pub const CRC_LEN: usize = 4;
/// One TUNNEL payload (128 bytes) holds one whole frame.
pub const MAX_FRAME: usize = 128;
pub const MAX_PAYLOAD: usize = MAX_FRAME - HEADER_LEN - CRC_LEN;

/// A frame that passed the CRC. Its version and type are not yet judged: the receiver acks a
/// frame with a wrong version or an unknown type, because its sequence number is trustworthy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RawFrame<'a> {
    pub version: u8,
    pub kind: u8,
    pub seq: u8,
    pub payload: &'a [u8],
}

/// Writes one frame into `out` and returns its length.
pub fn encode_frame(
    kind: u8,
    seq: u8,
    payload: &[u8],
    out: &mut [u8],
) -> Result<usize, ChannelError> {
    encode_frame_versioned(VERSION, kind, seq, payload, out)
}

/// As [`encode_frame`] with an explicit version byte (tests build frames of other versions).
pub fn encode_frame_versioned(
    version: u8,
    kind: u8,
    seq: u8,
    payload: &[u8],
    out: &mut [u8],
) -> Result<usize, ChannelError> {
    if payload.len() > MAX_PAYLOAD {
        return Err(ChannelError::Oversized {
            max: MAX_PAYLOAD,
            got: payload.len(),
        });
    }
    let total = HEADER_LEN + payload.len() + CRC_LEN;
    if out.len() < total {
        return Err(ChannelError::BufferTooSmall {
            need: total,
            got: out.len(),
        });
    }
    out[0] = MARKER;
    out[1] = version;
    out[2] = kind;
    out[3] = seq;
    out[4] = payload.len() as u8;
    out[HEADER_LEN..HEADER_LEN + payload.len()].copy_from_slice(payload);
    let crc = crc32(&out[1..HEADER_LEN + payload.len()]);
    out[HEADER_LEN + payload.len()..total].copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

/// Parses exactly one frame from `bytes` (a TUNNEL payload, or a frame a [`Deframer`] cut out).
pub fn parse_frame(bytes: &[u8]) -> Result<RawFrame<'_>, ChannelError> {
    if bytes.len() < HEADER_LEN + CRC_LEN {
        return Err(ChannelError::Truncated {
            need: HEADER_LEN + CRC_LEN,
            got: bytes.len(),
        });
    }
    if bytes[0] != MARKER {
        return Err(ChannelError::BadMarker { got: bytes[0] });
    }
    let len = bytes[4] as usize;
    if len > MAX_PAYLOAD {
        return Err(ChannelError::Oversized {
            max: MAX_PAYLOAD,
            got: len,
        });
    }
    let total = HEADER_LEN + len + CRC_LEN;
    if bytes.len() < total {
        return Err(ChannelError::Truncated {
            need: total,
            got: bytes.len(),
        });
    }
    if bytes.len() > total {
        return Err(ChannelError::TrailingBytes {
            expected: total,
            got: bytes.len(),
        });
    }
    let want = u32::from_le_bytes([
        bytes[total - 4],
        bytes[total - 3],
        bytes[total - 2],
        bytes[total - 1],
    ]);
    let got = crc32(&bytes[1..HEADER_LEN + len]);
    if want != got {
        return Err(ChannelError::BadCrc {
            expected: want,
            computed: got,
        });
    }
    Ok(RawFrame {
        version: bytes[1],
        kind: bytes[2],
        seq: bytes[3],
        payload: &bytes[HEADER_LEN..HEADER_LEN + len],
    })
}

/// Counters of a byte-stream receiver.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DeframerStats {
    pub frames: u64,
    pub bad_crc: u64,
    pub oversized: u64,
    pub skipped_bytes: u64,
}

/// Cuts frames out of a byte stream (the scripting UART), resynchronising on the marker after
/// garbage, a bad CRC or an impossible length. Fixed buffer: nothing is allocated per byte.
pub struct Deframer {
    buf: [u8; MAX_FRAME],
    len: usize,
    stats: DeframerStats,
}

impl Default for Deframer {
    fn default() -> Self {
        Deframer {
            buf: [0; MAX_FRAME],
            len: 0,
            stats: DeframerStats::default(),
        }
    }
}

impl Deframer {
    pub fn stats(&self) -> DeframerStats {
        self.stats
    }

    /// Feeds `input`, calling `on_frame` with every complete frame whose CRC checks.
    pub fn push(&mut self, input: &[u8], mut on_frame: impl FnMut(RawFrame<'_>)) {
        for &b in input {
            if self.len == 0 && b != MARKER {
                self.stats.skipped_bytes += 1;
                continue;
            }
            self.buf[self.len] = b;
            self.len += 1;
            self.drain(&mut on_frame);
        }
    }

    /// Emits every frame the buffer holds. Invariant: `buf[0]` is a marker whenever `len > 0`.
    fn drain(&mut self, on_frame: &mut impl FnMut(RawFrame<'_>)) {
        while self.len >= HEADER_LEN {
            let payload_len = self.buf[4] as usize;
            if payload_len > MAX_PAYLOAD {
                self.stats.oversized += 1;
                self.drop_front(1);
                continue;
            }
            let total = HEADER_LEN + payload_len + CRC_LEN;
            if self.len < total {
                return;
            }
            match parse_frame(&self.buf[..total]) {
                Ok(frame) => {
                    self.stats.frames += 1;
                    on_frame(frame);
                    self.drop_front(total);
                }
                Err(_) => {
                    // A false start: a real frame may begin inside what we held, so rescan
                    // from the byte after this marker rather than discarding the lot.
                    self.stats.bad_crc += 1;
                    self.drop_front(1);
                }
            }
        }
    }

    /// Removes `n` bytes, then any bytes before the next marker.
    fn drop_front(&mut self, n: usize) {
        let n = n.min(self.len);
        let next = (n..self.len)
            .find(|&i| self.buf[i] == MARKER)
            .unwrap_or(self.len);
        self.stats.skipped_bytes += (next - n) as u64;
        self.buf.copy_within(next..self.len, 0);
        self.len -= next;
    }
}
