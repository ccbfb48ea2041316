//! `mavlink:receive_chan()` hands scripts ArduPilot's C `mavlink_message_t`, not wire bytes.
//! Layouts as ArduPilot's modules/MAVLink/mavlink_msgs.lua reads them:
//! - 291 bytes (8-bit sysid): checksum u16, magic, len, incompat, compat, seq, sysid, compid,
//!   msgid u24, payload 264 (zero padded), ck[2], signature[13];
//! - 299 bytes (32-bit sysid, MAVLink 2.1): as above with sysid u32, then target sysid u32 and
//!   target compid u8 at the end.

use super::HostError;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};

pub const PAYLOAD_MAX: usize = 264;
pub const NARROW_LEN: usize = 291;
pub const WIDE_LEN: usize = 299;

/// Builds the struct ArduPilot would hand a script for `msg` from `header`.
pub fn message_struct(
    header: MavHeader,
    msg: &MavMessage,
    wide: bool,
) -> Result<Vec<u8>, HostError> {
    let mut wire = Vec::with_capacity(300);
    mavlink::write_versioned_msg(&mut wire, MavlinkVersion::V2, header, msg)
        .map_err(|e| HostError::Mavlink(format!("could not encode {}: {e}", msg.message_name())))?;
    // Wire v2: magic, len, incompat, compat, seq, sysid, compid, msgid[3], payload, crc[2].
    let len = wire[1] as usize;
    let payload = &wire[10..10 + len];
    let crc = [wire[10 + len], wire[11 + len]];
    let mut s = Vec::with_capacity(WIDE_LEN);
    s.extend_from_slice(&crc);
    s.extend_from_slice(&wire[0..5]); // magic, len, incompat, compat, seq
    if wide {
        s.extend_from_slice(&(wire[5] as u32).to_le_bytes());
    } else {
        s.push(wire[5]);
    }
    s.push(wire[6]);
    s.extend_from_slice(&wire[7..10]);
    let mut p = [0u8; PAYLOAD_MAX];
    p[..len].copy_from_slice(payload);
    s.extend_from_slice(&p);
    s.extend_from_slice(&crc);
    s.extend_from_slice(&[0u8; 13]);
    if wide {
        s.extend_from_slice(&[0u8; 5]);
    }
    debug_assert_eq!(s.len(), if wide { WIDE_LEN } else { NARROW_LEN });
    Ok(s)
}

/// Decodes what a script passed to `mavlink:send_chan(chan, msgid, payload)`.
pub fn decode_sent(msgid: u32, payload: &[u8]) -> Result<MavMessage, HostError> {
    MavMessage::parse(MavlinkVersion::V2, msgid, payload).map_err(|e| {
        HostError::Mavlink(format!(
            "script sent msgid {msgid} with a payload that does not parse: {e}"
        ))
    })
}
