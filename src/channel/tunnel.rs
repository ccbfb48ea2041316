//! The MAVLink transport: one channel frame per TUNNEL (id 385) message on the main link, for
//! vehicles with no spare UART.
//!
//! `payload_type` is 0 (MAV_TUNNEL_PAYLOAD_TYPE_UNKNOWN), not a private code ≥ 32768: the
//! `mavlink` crate decodes that field into a closed enum and rejects any unlisted value, so a
//! private code could be neither sent nor received through its typed API. The frame's own
//! marker, version and CRC-32 tell our frames apart from anyone else's TUNNEL traffic.

use super::frame::MAX_FRAME;
use super::ChannelError;
use mavlink::dialects::ardupilotmega::{MavMessage, MavTunnelPayloadType, TUNNEL_DATA};

pub const TUNNEL_MSG_ID: u32 = 385;
pub const PAYLOAD_TYPE: u16 = 0;

/// Wraps one encoded frame for `target_system`/`target_component`.
pub fn wrap(
    frame: &[u8],
    target_system: u8,
    target_component: u8,
) -> Result<MavMessage, ChannelError> {
    if frame.len() > MAX_FRAME {
        return Err(ChannelError::Oversized {
            max: MAX_FRAME,
            got: frame.len(),
        });
    }
    let mut payload = [0u8; 128];
    payload[..frame.len()].copy_from_slice(frame);
    Ok(MavMessage::TUNNEL(TUNNEL_DATA {
        payload_type: MavTunnelPayloadType::MAV_TUNNEL_PAYLOAD_TYPE_UNKNOWN,
        target_system,
        target_component,
        payload_length: frame.len() as u8,
        payload,
    }))
}

/// The frame bytes a TUNNEL message carries.
pub fn unwrap(msg: &TUNNEL_DATA) -> Result<&[u8], ChannelError> {
    if msg.payload_length as usize > msg.payload.len() {
        return Err(ChannelError::BadTunnelLength {
            got: msg.payload_length,
        });
    }
    Ok(&msg.payload[..msg.payload_length as usize])
}
