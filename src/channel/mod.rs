//! The framed message channel between the companion and the ArduPilot Lua scripts in `lua/`.
//!
//! Layers, each its own file: `crc` (CRC-32), `frame` (marker, version, type, sequence, length,
//! CRC; stream deframing), `message` (what each type carries; factor packing), `tunnel` (one
//! frame per MAVLink TUNNEL message), `uplink` (the sender's pacing, retries and acks, a plain
//! synchronous struct driven by a clock), `transport` (replies from either transport into the
//! sender). docs/channel.md is the protocol's specification; the
//! Lua side (in `lua/nfft_mixer.lua`) is checked byte for byte against tests/data/channel_vectors.lua.

pub mod crc;
pub mod frame;
pub mod message;
pub mod transport;
pub mod tunnel;
pub mod uplink;

pub use frame::{encode_frame, parse_frame, Deframer, RawFrame, MAX_FRAME, MAX_PAYLOAD, VERSION};
pub use message::{AckStatus, EtaReport, Health, Message, MixerUpdate};
pub use uplink::{Uplink, UplinkConfig, UplinkStats};

/// Everything that can go wrong encoding or decoding a frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChannelError {
    #[error("payload of {got} bytes exceeds the maximum of {max}")]
    Oversized { max: usize, got: usize },
    #[error("output buffer too small: need {need} bytes, have {got}")]
    BufferTooSmall { need: usize, got: usize },
    #[error("frame truncated: need {need} bytes, got {got}")]
    Truncated { need: usize, got: usize },
    #[error("frame of {expected} bytes followed by {got} in total")]
    TrailingBytes { expected: usize, got: usize },
    #[error("expected start marker 0xFA, got {got:#04x}")]
    BadMarker { got: u8 },
    #[error("CRC mismatch: frame says {expected:#010x}, computed {computed:#010x}")]
    BadCrc { expected: u32, computed: u32 },
    #[error("protocol version {got} not supported (this build speaks {VERSION})")]
    BadVersion { got: u8 },
    #[error("unknown frame type {kind:#04x}")]
    UnknownType { kind: u8 },
    #[error("frame type {kind:#04x} with a {got}-byte payload does not match its layout")]
    BadLength { kind: u8, got: usize },
    #[error("motor mask {mask:#06x} is empty or names motors above 12")]
    BadMask { mask: u16 },
    #[error("factor exponent word {word:#06x} has a column exponent above 3")]
    BadExponent { word: u16 },
    #[error("{what} is not finite")]
    NotFinite { what: &'static str },
    #[error("factor {value} for motor {motor} is outside [-4, 4] (throttle [0, 4])")]
    FactorOutOfRange { motor: usize, value: f32 },
    #[error("feed-forward {value} m/s² is beyond the script's limit of {max} m/s² (NFFT_FF_MAX)")]
    AccelOutOfRange { value: f32, max: f32 },
    #[error("η̂ byte {raw} is above 200 (1.0)")]
    EtaOutOfRange { raw: u8 },
    #[error("TUNNEL payload_length {got} exceeds 128")]
    BadTunnelLength { got: u8 },
}

/// Decodes a whole frame (as cut by a [`Deframer`] or carried by a TUNNEL) into its sequence
/// number and message, checking the version.
pub fn decode(bytes: &[u8]) -> Result<(u8, Message), ChannelError> {
    let f = parse_frame(bytes)?;
    decode_raw(&f)
}

/// As [`decode`], for a frame already parsed.
pub fn decode_raw(f: &RawFrame<'_>) -> Result<(u8, Message), ChannelError> {
    if f.version != VERSION {
        return Err(ChannelError::BadVersion { got: f.version });
    }
    Ok((f.seq, Message::decode(f.kind, f.payload)?))
}
