//! Message layer: what each frame type carries, and how factors are packed.
//!
//! Mixer factors travel as 12-bit integers with one power-of-two scale per column
//! (throttle, roll, pitch, yaw): `value = raw · 2^(e − 11)`, `e ∈ 0..=3`, `raw ∈ [0, 4095]` for
//! throttle (never negative) and `raw ∈ [−2048, 2047]` for roll, pitch and yaw. Scaling by a power of two is exact in f32 and in Lua's floats, so the factor
//! the flight controller loads is bit-for-bit the factor [`MixerUpdate::decode`] returns here.
//! Packing is what lets a whole 8-motor table plus feed-forward fit a 50 Hz update in a third
//! of a 115 200-baud UART (docs/channel.md has the budget).

use super::frame::{encode_frame, MAX_FRAME, MAX_PAYLOAD};
use super::ChannelError;
use crate::model::{FactorTable, MotorFactors, MAX_MOTORS};

/// Frame types, companion → flight controller.
pub mod kind {
    pub const MIXER: u8 = 0x01;
    pub const FEEDFORWARD: u8 = 0x02;
    pub const INJECT: u8 = 0x03;
    pub const HEARTBEAT: u8 = 0x04;
    pub const REVERT: u8 = 0x05;
    /// The effectiveness estimate η̂ behind the mixer, for the pilot's eyes only (never flown).
    pub const ETA: u8 = 0x06;
    /// Flight controller → companion.
    pub const ACK: u8 = 0x81;
    pub const HEALTH: u8 = 0x82;
}

/// Largest factor magnitude the flight controller accepts (and so the encoder sends).
pub const MAX_FACTOR: f32 = 4.0;
/// Largest feed-forward acceleration per NED axis the script accepts by default, m/s²
/// (its NFFT_FF_MAX parameter).
pub const DEFAULT_MAX_ACCEL_MSS: f32 = 5.0;
const RAW_MAX: i32 = 2047;
const RAW_MIN: i32 = -2048;
const MAX_EXP: u8 = 3;

pub mod mixer_flags {
    /// The rows cover every motor of the vehicle: the table replaces the current one.
    pub const FULL: u8 = 0x01;
    /// Three f32 of feed-forward follow the rows.
    pub const FEEDFORWARD: u8 = 0x02;
}

/// What the flight controller answers in an ack. Numbers are on the wire; keep them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum AckStatus {
    Applied = 0,
    BadVersion = 1,
    UnknownType = 2,
    BadLength = 3,
    StaleSeq = 4,
    NotFinite = 5,
    OutOfBounds = 6,
    MotorCount = 7,
    BaseMismatch = 8,
    Disabled = 9,
    ApplyFailed = 10,
    Busy = 11,
}

impl AckStatus {
    pub fn from_u8(v: u8) -> Option<AckStatus> {
        use AckStatus::*;
        Some(match v {
            0 => Applied,
            1 => BadVersion,
            2 => UnknownType,
            3 => BadLength,
            4 => StaleSeq,
            5 => NotFinite,
            6 => OutOfBounds,
            7 => MotorCount,
            8 => BaseMismatch,
            9 => Disabled,
            10 => ApplyFailed,
            11 => Busy,
            _ => return None,
        })
    }

    pub fn as_str(self) -> &'static str {
        use AckStatus::*;
        match self {
            Applied => "applied",
            BadVersion => "bad version",
            UnknownType => "unknown type",
            BadLength => "bad length",
            StaleSeq => "stale or replayed sequence",
            NotFinite => "value not finite",
            OutOfBounds => "value out of bounds",
            MotorCount => "motor count does not match the vehicle",
            BaseMismatch => "patch base is not the applied table",
            Disabled => "disabled by parameter",
            ApplyFailed => "flight controller refused the values",
            Busy => "busy",
        }
    }
}

/// A mixer table, whole or the rows that changed, optionally with feed-forward.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MixerUpdate {
    /// The rows replace the whole table (mask must cover exactly the vehicle's motors).
    pub full: bool,
    /// For a patch: the sequence number of the mixer frame whose table it modifies.
    pub base_seq: u8,
    /// Bit i set: row for ArduPilot motor i+1 present.
    pub mask: u16,
    /// Indexed by motor; only rows in `mask` mean anything.
    pub rows: [MotorFactors; MAX_MOTORS],
    /// NED acceleration offset, m/s².
    pub accel_ned_mss: Option<[f32; 3]>,
}

impl MixerUpdate {
    /// The whole table.
    pub fn full(table: &FactorTable, accel_ned_mss: Option<[f32; 3]>) -> MixerUpdate {
        let mut rows = [MotorFactors::default(); MAX_MOTORS];
        rows[..table.len()].copy_from_slice(table.rows());
        MixerUpdate {
            full: true,
            base_seq: 0,
            mask: ((1u32 << table.len()) - 1) as u16,
            rows,
            accel_ned_mss,
        }
    }

    /// The rows of `new` that differ from `old`, to be applied on top of the table that mixer
    /// frame `base_seq` installed. `None` when the tables differ in length.
    pub fn patch(
        base_seq: u8,
        old: &FactorTable,
        new: &FactorTable,
        accel_ned_mss: Option<[f32; 3]>,
    ) -> Option<MixerUpdate> {
        if old.len() != new.len() {
            return None;
        }
        let mut rows = [MotorFactors::default(); MAX_MOTORS];
        let mut mask = 0u16;
        for (i, (a, b)) in old.rows().iter().zip(new.rows()).enumerate() {
            if a != b {
                mask |= 1 << i;
                rows[i] = *b;
            }
        }
        Some(MixerUpdate {
            full: false,
            base_seq,
            mask,
            rows,
            accel_ned_mss,
        })
    }

    pub fn row_count(&self) -> usize {
        self.mask.count_ones() as usize
    }

    /// `base` with this update's rows laid over it.
    pub fn apply_to(&self, base: &FactorTable) -> FactorTable {
        let mut t = *base;
        for (i, row) in t.rows_mut().iter_mut().enumerate() {
            if self.mask & (1 << i) != 0 {
                *row = self.rows[i];
            }
        }
        t
    }

    fn encoded_len(&self) -> usize {
        6 + 6 * self.row_count() + if self.accel_ned_mss.is_some() { 12 } else { 0 }
    }

    fn encode(&self, out: &mut [u8]) -> Result<usize, ChannelError> {
        if self.mask == 0 || (self.mask as u32) >> MAX_MOTORS != 0 {
            return Err(ChannelError::BadMask { mask: self.mask });
        }
        let len = self.encoded_len();
        let mut exps = [0u8; 4];
        for (axis, e) in exps.iter_mut().enumerate() {
            let mut max_abs = 0.0f32;
            for (i, row) in self.rows.iter().enumerate() {
                if self.mask & (1 << i) == 0 {
                    continue;
                }
                let v = axis_value(row, axis);
                if !v.is_finite() {
                    return Err(ChannelError::NotFinite {
                        what: "mixer factor",
                    });
                }
                if v.abs() > MAX_FACTOR || (axis == 0 && v < 0.0) {
                    return Err(ChannelError::FactorOutOfRange {
                        motor: i + 1,
                        value: v,
                    });
                }
                max_abs = max_abs.max(v.abs());
            }
            *e = (0..=MAX_EXP)
                .find(|&e| quantise(max_abs, e, axis).is_some())
                .unwrap_or(MAX_EXP);
        }
        out[0] = (if self.full { mixer_flags::FULL } else { 0 })
            | (if self.accel_ned_mss.is_some() {
                mixer_flags::FEEDFORWARD
            } else {
                0
            });
        out[1] = self.base_seq;
        out[2..4].copy_from_slice(&self.mask.to_le_bytes());
        let exp_word =
            exps[0] as u16 | (exps[1] as u16) << 4 | (exps[2] as u16) << 8 | (exps[3] as u16) << 12;
        out[4..6].copy_from_slice(&exp_word.to_le_bytes());
        let mut at = 6;
        for (i, row) in self.rows.iter().enumerate() {
            if self.mask & (1 << i) == 0 {
                continue;
            }
            let mut raw = [0i32; 4];
            for (axis, r) in raw.iter_mut().enumerate() {
                let v = axis_value(row, axis);
                *r = quantise(v, exps[axis], axis).ok_or(ChannelError::FactorOutOfRange {
                    motor: i + 1,
                    value: v,
                })?;
            }
            put_pair(&mut out[at..at + 3], raw[0], raw[1]);
            put_pair(&mut out[at + 3..at + 6], raw[2], raw[3]);
            at += 6;
        }
        if let Some(a) = self.accel_ned_mss {
            put_accel(&mut out[at..at + 12], a)?;
            at += 12;
        }
        debug_assert_eq!(at, len);
        Ok(len)
    }

    /// Decodes a mixer payload. Checks structure only (length, mask, exponents); the bounds a
    /// flight controller enforces are in [`MixerUpdate::check`].
    pub fn decode(p: &[u8]) -> Result<MixerUpdate, ChannelError> {
        if p.len() < 6 {
            return Err(ChannelError::BadLength {
                kind: kind::MIXER,
                got: p.len(),
            });
        }
        let flags = p[0];
        let mask = u16::from_le_bytes([p[2], p[3]]);
        let has_ff = flags & mixer_flags::FEEDFORWARD != 0;
        let rows_n = mask.count_ones() as usize;
        let want = 6 + 6 * rows_n + if has_ff { 12 } else { 0 };
        if p.len() != want || flags & !(mixer_flags::FULL | mixer_flags::FEEDFORWARD) != 0 {
            return Err(ChannelError::BadLength {
                kind: kind::MIXER,
                got: p.len(),
            });
        }
        if mask == 0 || (mask as u32) >> MAX_MOTORS != 0 {
            return Err(ChannelError::BadMask { mask });
        }
        let exp_word = u16::from_le_bytes([p[4], p[5]]);
        let exps = [
            exp_word & 0xF,
            (exp_word >> 4) & 0xF,
            (exp_word >> 8) & 0xF,
            exp_word >> 12,
        ];
        if exps.iter().any(|&e| e > MAX_EXP as u16) {
            return Err(ChannelError::BadExponent { word: exp_word });
        }
        let mut rows = [MotorFactors::default(); MAX_MOTORS];
        let mut at = 6;
        for (i, row) in rows.iter_mut().enumerate() {
            if mask & (1 << i) == 0 {
                continue;
            }
            let (t, r) = get_pair(&p[at..at + 3]);
            let (pi, y) = get_pair(&p[at + 3..at + 6]);
            // Throttle is never negative, so its column is unsigned: twice the resolution.
            let (t, r, pi, y) = (t as i32, sign_extend(r), sign_extend(pi), sign_extend(y));
            *row = MotorFactors {
                throttle: dequantise(t, exps[0] as u8),
                roll: dequantise(r, exps[1] as u8),
                pitch: dequantise(pi, exps[2] as u8),
                yaw: dequantise(y, exps[3] as u8),
            };
            at += 6;
        }
        let accel_ned_mss = if has_ff {
            Some(get_accel(&p[at..at + 12]))
        } else {
            None
        };
        Ok(MixerUpdate {
            full: flags & mixer_flags::FULL != 0,
            base_seq: p[1],
            mask,
            rows,
            accel_ned_mss,
        })
    }
}

fn axis_value(row: &MotorFactors, axis: usize) -> f32 {
    match axis {
        0 => row.throttle,
        1 => row.roll,
        2 => row.pitch,
        _ => row.yaw,
    }
}

/// `axis` 0 (throttle) is unsigned, 0..=4095; the others are signed, −2048..=2047.
fn quantise(v: f32, e: u8, axis: usize) -> Option<i32> {
    let raw = (v as f64 * f64::from(1u32 << (11 - e as u32))).round();
    let (lo, hi) = if axis == 0 {
        (0, 2 * RAW_MAX + 1)
    } else {
        (RAW_MIN, RAW_MAX)
    };
    if raw >= lo as f64 && raw <= hi as f64 {
        Some(raw as i32)
    } else {
        None
    }
}

fn dequantise(raw: i32, e: u8) -> f32 {
    // Exact: a 12-bit integer times a power of two.
    raw as f32 / (1u32 << (11 - e as u32)) as f32
}

fn put_pair(out: &mut [u8], a: i32, b: i32) {
    let w = (a as u32 & 0xFFF) | ((b as u32 & 0xFFF) << 12);
    out.copy_from_slice(&w.to_le_bytes()[..3]);
}

fn get_pair(p: &[u8]) -> (u32, u32) {
    let w = p[0] as u32 | (p[1] as u32) << 8 | (p[2] as u32) << 16;
    (w & 0xFFF, w >> 12)
}

fn sign_extend(v: u32) -> i32 {
    if v >= 0x800 {
        v as i32 - 0x1000
    } else {
        v as i32
    }
}

fn put_accel(out: &mut [u8], a: [f32; 3]) -> Result<(), ChannelError> {
    if a.iter().any(|v| !v.is_finite()) {
        return Err(ChannelError::NotFinite {
            what: "feed-forward",
        });
    }
    for (k, v) in a.iter().enumerate() {
        out[4 * k..4 * k + 4].copy_from_slice(&v.to_le_bytes());
    }
    Ok(())
}

fn get_accel(p: &[u8]) -> [f32; 3] {
    let f = |k: usize| f32::from_le_bytes([p[4 * k], p[4 * k + 1], p[4 * k + 2], p[4 * k + 3]]);
    [f(0), f(1), f(2)]
}

/// Everything a frame can carry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Message {
    Mixer(MixerUpdate),
    /// NED acceleration offset for `poscontrol:set_posvelaccel_offset`, m/s².
    FeedForward {
        accel_ned_mss: [f32; 3],
    },
    /// Force ArduPilot motor `motor` (1-based) to `effectiveness` ∈ [0, 1] for `duration_ms`.
    Inject {
        motor: u8,
        effectiveness: f32,
        duration_ms: u16,
    },
    Heartbeat,
    /// Go back to the nominal mixer and clear feed-forward now.
    Revert,
    Eta(EtaReport),
    Ack {
        seq: u8,
        kind: u8,
        status: u8,
    },
    Health(Health),
}

/// Steps of η̂ on the wire: one byte per motor, `raw / ETA_STEPS`.
pub const ETA_STEPS: u8 = 200;

/// The shaped effectiveness estimate η̂ (0 = dead, 1 = nominal) the companion built its mixer
/// for: the script announces, publishes and logs it, and flies nothing from it. Its own type,
/// so a script that predates it acks `unknown type` and the mixer is untouched.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EtaReport {
    motors: u8,
    raw: [u8; MAX_MOTORS],
}

impl EtaReport {
    /// η̂ of `eta.len()` motors (1..=12), each clamped to 0..1 and rounded to 1/200.
    pub fn new(eta: &[f64]) -> Result<EtaReport, ChannelError> {
        if eta.is_empty() || eta.len() > MAX_MOTORS {
            return Err(ChannelError::BadLength {
                kind: kind::ETA,
                got: eta.len(),
            });
        }
        if eta.iter().any(|e| !e.is_finite()) {
            return Err(ChannelError::NotFinite { what: "eta" });
        }
        let mut raw = [0u8; MAX_MOTORS];
        for (r, e) in raw.iter_mut().zip(eta) {
            *r = (e.clamp(0.0, 1.0) * f64::from(ETA_STEPS)).round() as u8;
        }
        Ok(EtaReport {
            motors: eta.len() as u8,
            raw,
        })
    }

    pub fn len(&self) -> usize {
        usize::from(self.motors)
    }

    pub fn is_empty(&self) -> bool {
        self.motors == 0
    }

    /// The bytes on the wire, one per motor.
    pub fn raw(&self) -> &[u8] {
        &self.raw[..self.len()]
    }

    /// η̂ of motor `i` (0-based) as the flight controller reads it.
    pub fn eta(&self, i: usize) -> f32 {
        f32::from(self.raw[i]) / f32::from(ETA_STEPS)
    }
}

/// The flight controller's view of the channel, sent about once a second.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Health {
    /// Frames that passed the CRC (wrapping counters).
    pub frames_good: u16,
    /// Bytes or frames lost to bad CRC, bad marker or impossible length.
    pub frames_bad: u16,
    /// Frames that passed the CRC but were rejected (any non-applied ack).
    pub frames_rejected: u16,
    pub watchdog_trips: u16,
    /// 0: nominal mixer, 1: companion mixer active.
    pub mixer_state: u8,
    /// Last rejection's [`AckStatus`] number, 0 if none.
    pub last_reject: u8,
}

impl Message {
    pub fn kind(&self) -> u8 {
        match self {
            Message::Mixer(_) => kind::MIXER,
            Message::FeedForward { .. } => kind::FEEDFORWARD,
            Message::Inject { .. } => kind::INJECT,
            Message::Heartbeat => kind::HEARTBEAT,
            Message::Revert => kind::REVERT,
            Message::Eta(_) => kind::ETA,
            Message::Ack { .. } => kind::ACK,
            Message::Health(_) => kind::HEALTH,
        }
    }

    /// Encodes the payload into `out`, returning its length.
    pub fn encode_payload(&self, out: &mut [u8; MAX_PAYLOAD]) -> Result<usize, ChannelError> {
        Ok(match *self {
            Message::Mixer(m) => m.encode(out)?,
            Message::FeedForward { accel_ned_mss } => {
                put_accel(&mut out[..12], accel_ned_mss)?;
                12
            }
            Message::Inject {
                motor,
                effectiveness,
                duration_ms,
            } => {
                if !effectiveness.is_finite() {
                    return Err(ChannelError::NotFinite {
                        what: "effectiveness",
                    });
                }
                out[0] = motor;
                out[1..5].copy_from_slice(&effectiveness.to_le_bytes());
                out[5..7].copy_from_slice(&duration_ms.to_le_bytes());
                7
            }
            Message::Heartbeat | Message::Revert => 0,
            Message::Eta(e) => {
                out[..e.len()].copy_from_slice(e.raw());
                e.len()
            }
            Message::Ack { seq, kind, status } => {
                out[..3].copy_from_slice(&[seq, kind, status]);
                3
            }
            Message::Health(h) => {
                out[0..2].copy_from_slice(&h.frames_good.to_le_bytes());
                out[2..4].copy_from_slice(&h.frames_bad.to_le_bytes());
                out[4..6].copy_from_slice(&h.frames_rejected.to_le_bytes());
                out[6..8].copy_from_slice(&h.watchdog_trips.to_le_bytes());
                out[8] = h.mixer_state;
                out[9] = h.last_reject;
                10
            }
        })
    }

    /// Encodes a whole frame with sequence number `seq` into `out`, returning its length.
    pub fn encode(&self, seq: u8, out: &mut [u8; MAX_FRAME]) -> Result<usize, ChannelError> {
        let mut payload = [0u8; MAX_PAYLOAD];
        let n = self.encode_payload(&mut payload)?;
        encode_frame(self.kind(), seq, &payload[..n], out)
    }

    /// Decodes the payload of a frame of type `kind`.
    pub fn decode(kind: u8, p: &[u8]) -> Result<Message, ChannelError> {
        let want = |n: usize| {
            if p.len() == n {
                Ok(())
            } else {
                Err(ChannelError::BadLength { kind, got: p.len() })
            }
        };
        let u16_at = |i: usize| u16::from_le_bytes([p[i], p[i + 1]]);
        Ok(match kind {
            kind::MIXER => Message::Mixer(MixerUpdate::decode(p)?),
            kind::FEEDFORWARD => {
                want(12)?;
                Message::FeedForward {
                    accel_ned_mss: get_accel(p),
                }
            }
            kind::INJECT => {
                want(7)?;
                Message::Inject {
                    motor: p[0],
                    effectiveness: f32::from_le_bytes([p[1], p[2], p[3], p[4]]),
                    duration_ms: u16_at(5),
                }
            }
            kind::HEARTBEAT => {
                want(0)?;
                Message::Heartbeat
            }
            kind::REVERT => {
                want(0)?;
                Message::Revert
            }
            kind::ETA => {
                if p.is_empty() || p.len() > MAX_MOTORS {
                    return Err(ChannelError::BadLength { kind, got: p.len() });
                }
                if let Some(&raw) = p.iter().find(|&&r| r > ETA_STEPS) {
                    return Err(ChannelError::EtaOutOfRange { raw });
                }
                let mut raw = [0u8; MAX_MOTORS];
                raw[..p.len()].copy_from_slice(p);
                Message::Eta(EtaReport {
                    motors: p.len() as u8,
                    raw,
                })
            }
            kind::ACK => {
                want(3)?;
                Message::Ack {
                    seq: p[0],
                    kind: p[1],
                    status: p[2],
                }
            }
            kind::HEALTH => {
                want(10)?;
                Message::Health(Health {
                    frames_good: u16_at(0),
                    frames_bad: u16_at(2),
                    frames_rejected: u16_at(4),
                    watchdog_trips: u16_at(6),
                    mixer_state: p[8],
                    last_reject: p[9],
                })
            }
            other => return Err(ChannelError::UnknownType { kind: other }),
        })
    }
}
