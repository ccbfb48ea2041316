//! The few messages the bridge itself originates, built in one place so their fields
//! (types, ids, units) are chosen once.

use mavlink::dialects::ardupilotmega::*;

/// Our heartbeat: an onboard controller, not an autopilot, so ArduPilot and GCSs do not
/// mistake us for a vehicle (MAV_AUTOPILOT_INVALID is what companion software sends).
pub fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// MAV_CMD_SET_MESSAGE_INTERVAL for `message_id`, `interval_us` between messages.
pub fn set_message_interval(
    target_system: u8,
    target_component: u8,
    message_id: u32,
    interval_us: f32,
) -> MavMessage {
    // param7 0: send on the link that asked (ArduPilot's GCS_MAVLINK::set_message_interval).
    command_long(
        target_system,
        target_component,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [message_id as f32, interval_us],
    )
}

pub fn param_request_read(target_system: u8, target_component: u8, name: &str) -> MavMessage {
    MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system,
        target_component,
        param_id: name.into(),
    })
}

/// STATUSTEXT for the GCS; text longer than the 50-byte field is cut on a character boundary,
/// as ArduPilot cuts it (no chunking: our status lines are short on purpose).
pub fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    let mut end = text.len().min(50);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let mut bytes = [0u8; 50];
    bytes[..end].copy_from_slice(&text.as_bytes()[..end]);
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: bytes.into(),
        id: 0,
        chunk_seq: 0,
    })
}

/// The NUL-padded 16-byte parameter name as text.
pub fn param_name(id: &mavlink::types::CharArray<16>) -> String {
    let bytes: &[u8] = &id[..];
    let end = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// MAV_CMD_DO_PARACHUTE with PARACHUTE_RELEASE: ArduPilot's AP_Parachute releases at once
/// (with CHUTE_ENABLED 1) and stops the motors.
pub fn parachute_release(target_system: u8, target_component: u8) -> MavMessage {
    command_long(
        target_system,
        target_component,
        MavCmd::MAV_CMD_DO_PARACHUTE,
        [ParachuteAction::PARACHUTE_RELEASE as u32 as f32, 0.0],
    )
}

/// MAV_CMD_DO_SET_MODE to ArduCopter's LAND (custom mode 9).
pub fn set_mode_land(target_system: u8, target_component: u8) -> MavMessage {
    command_long(
        target_system,
        target_component,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [
            MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
            crate::sitl::autopilot::CopterMode::Land.custom_mode() as f32,
        ],
    )
}

/// COMMAND_LONG with `param1` and `param2`, the other parameters 0.
fn command_long(
    target_system: u8,
    target_component: u8,
    command: MavCmd,
    [param1, param2]: [f32; 2],
) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1,
        param2,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command,
        target_system,
        target_component,
        confirmation: 0,
    })
}
