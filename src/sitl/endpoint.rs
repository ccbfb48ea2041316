//! The MAVLink face of the embedded vehicle: it answers as ArduCopter SITL does.
//!
//! A plain synchronous core: `handle` takes one received message, `poll` emits what is due.
//! The tokio task around it only moves bytes. Behaviours copied from a running ArduCopter SITL
//! (4.7-dev), because a bridge tuned here must work there:
//! - streams are off until MAV_CMD_SET_MESSAGE_INTERVAL asks for them; 3 ms is the floor;
//! - ESC_TELEMETRY_5_TO_8 cannot be requested alone: a 1_TO_4 request brings both;
//! - STATUSTEXT goes only to a link that has sent something;
//! - PARAM_SET of an unknown name is ignored, of a known one is echoed as PARAM_VALUE.

use std::collections::VecDeque;

use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, MessageData};
use nalgebra::Vector3;

use crate::link::messages::statustext;

use super::autopilot::{Autopilot, CopterMode, GuidedTarget, VehicleSnapshot};

/// ArduPilot refuses message intervals below this.
pub const MIN_INTERVAL_US: u64 = 3_000;
const HEARTBEAT_INTERVAL_US: u64 = 1_000_000;
/// How many PARAM_VALUEs one `poll` may emit while streaming the list, so a list request
/// cannot starve telemetry.
const PARAMS_PER_POLL: usize = 20;
const MAX_PENDING_TEXT: usize = 32;
/// ArduPilot's magic number for a forced disarm (param2 of MAV_CMD_COMPONENT_ARM_DISARM).
const FORCE_DISARM_MAGIC: f32 = 21196.0;

const STREAMABLE: [u32; 7] = [
    HIGHRES_IMU_DATA::ID,
    ATTITUDE_DATA::ID,
    ATTITUDE_QUATERNION_DATA::ID,
    LOCAL_POSITION_NED_DATA::ID,
    SERVO_OUTPUT_RAW_DATA::ID,
    ESC_TELEMETRY_1_TO_4_DATA::ID,
    SYS_STATUS_DATA::ID,
];

#[derive(Clone, Copy, Debug)]
struct Stream {
    message_id: u32,
    interval_us: u64,
    next_due_us: u64,
}

/// Counters a test or the status line can read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EndpointStats {
    pub received: u64,
    pub ignored_other_target: u64,
    pub unsupported_commands: u64,
}

/// Messages the endpoint does not act on itself but that are addressed to the vehicle
/// (TUNNEL frames for the Lua scripts, for one) go back to the caller to route.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Handled {
    Done,
    Forward,
}

pub struct SitlEndpoint {
    system_id: u8,
    component_id: u8,
    motor_count: usize,
    streams: Vec<Stream>,
    next_heartbeat_us: u64,
    param_stream_next: Option<usize>,
    peer_seen: bool,
    pending_text: VecDeque<(MavSeverity, String)>,
    stats: EndpointStats,
}

impl SitlEndpoint {
    pub fn new(system_id: u8, motor_count: usize) -> SitlEndpoint {
        SitlEndpoint {
            system_id,
            component_id: 1,
            motor_count,
            streams: Vec::with_capacity(STREAMABLE.len()),
            next_heartbeat_us: 0,
            param_stream_next: None,
            peer_seen: false,
            pending_text: VecDeque::with_capacity(MAX_PENDING_TEXT),
            stats: EndpointStats::default(),
        }
    }

    pub fn header(&self, sequence: u8) -> MavHeader {
        MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence,
        }
    }

    pub fn stats(&self) -> EndpointStats {
        self.stats
    }

    pub fn peer_seen(&self) -> bool {
        self.peer_seen
    }

    /// Queues a STATUSTEXT; it is sent once a peer has spoken. The oldest is dropped when full.
    pub fn status_text(&mut self, severity: MavSeverity, text: impl Into<String>) {
        if self.pending_text.len() == MAX_PENDING_TEXT {
            self.pending_text.pop_front();
        }
        self.pending_text.push_back((severity, text.into()));
    }

    fn addressed_to_us(&self, target_system: u8) -> bool {
        target_system == 0 || target_system == self.system_id
    }

    pub fn handle(
        &mut self,
        _header: &MavHeader,
        msg: &MavMessage,
        ap: &mut dyn Autopilot,
        out: &mut Vec<MavMessage>,
    ) -> Handled {
        self.stats.received += 1;
        self.peer_seen = true;
        match msg {
            MavMessage::COMMAND_LONG(cmd) => {
                if !self.addressed_to_us(cmd.target_system) {
                    self.stats.ignored_other_target += 1;
                    return Handled::Done;
                }
                let result = self.command(cmd, ap);
                out.push(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                    command: cmd.command,
                    result,
                    progress: 0,
                    result_param2: 0,
                    target_system: 0,
                    target_component: 0,
                }));
            }
            // Superseded by MAV_CMD_DO_SET_MODE, but MAVProxy and pymavlink still send it and
            // ArduCopter still obeys it.
            #[allow(deprecated)]
            MavMessage::SET_MODE(m) if self.addressed_to_us(m.target_system) => {
                self.set_mode(m.custom_mode, ap);
            }
            MavMessage::PARAM_REQUEST_LIST(r) if self.addressed_to_us(r.target_system) => {
                self.param_stream_next = Some(0);
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                if !self.addressed_to_us(r.target_system) {
                    return Handled::Done;
                }
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize)
                } else {
                    ap.param_index(r.param_id.to_str().unwrap_or_default())
                };
                if let Some(v) = index.and_then(|i| param_value(ap, i)) {
                    out.push(v);
                }
            }
            MavMessage::PARAM_SET(p) => {
                if !self.addressed_to_us(p.target_system) {
                    return Handled::Done;
                }
                let name = p.param_id.to_str().unwrap_or_default();
                if p.param_value.is_finite() && ap.param_set(name, p.param_value) {
                    if let Some(v) = ap.param_index(name).and_then(|i| param_value(ap, i)) {
                        out.push(v);
                    }
                }
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) => {
                if !self.addressed_to_us(t.target_system) {
                    return Handled::Done;
                }
                if t.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
                    self.status_text(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Guided: only MAV_FRAME_LOCAL_NED targets are supported",
                    );
                    return Handled::Done;
                }
                if let Err(e) = ap.guided_target(guided_target(t)) {
                    self.status_text(MavSeverity::MAV_SEVERITY_WARNING, e);
                }
            }
            MavMessage::TUNNEL(t) => {
                if self.addressed_to_us(t.target_system) {
                    return Handled::Forward;
                }
                self.stats.ignored_other_target += 1;
            }
            _ => {}
        }
        Handled::Done
    }

    fn set_mode(&mut self, custom_mode: u32, ap: &mut dyn Autopilot) -> MavResult {
        let Some(mode) = CopterMode::from_custom_mode(custom_mode) else {
            self.status_text(
                MavSeverity::MAV_SEVERITY_WARNING,
                format!("Mode change to {custom_mode} failed: unsupported"),
            );
            return MavResult::MAV_RESULT_UNSUPPORTED;
        };
        match ap.set_mode(mode) {
            Ok(()) => MavResult::MAV_RESULT_ACCEPTED,
            Err(e) => {
                self.status_text(MavSeverity::MAV_SEVERITY_WARNING, e);
                MavResult::MAV_RESULT_FAILED
            }
        }
    }

    fn command(&mut self, cmd: &COMMAND_LONG_DATA, ap: &mut dyn Autopilot) -> MavResult {
        let report = |this: &mut Self, r: Result<(), String>| match r {
            Ok(()) => MavResult::MAV_RESULT_ACCEPTED,
            Err(e) => {
                this.status_text(MavSeverity::MAV_SEVERITY_CRITICAL, e);
                MavResult::MAV_RESULT_FAILED
            }
        };
        match cmd.command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                if cmd.param1 >= 0.5 {
                    let r = ap.arm();
                    report(self, r)
                } else if ap.armed()
                    && cmd.param2 != FORCE_DISARM_MAGIC
                    && ap.snapshot().position_ned_m.z < -0.5
                {
                    self.status_text(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "Disarm: vehicle is flying; use force to disarm",
                    );
                    MavResult::MAV_RESULT_FAILED
                } else {
                    let r = ap.disarm();
                    report(self, r)
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                let r = ap.takeoff(f64::from(cmd.param7));
                report(self, r)
            }
            MavCmd::MAV_CMD_DO_SET_MODE => self.set_mode(cmd.param2 as u32, ap),
            MavCmd::MAV_CMD_DO_PARACHUTE
                if cmd.param1 == ParachuteAction::PARACHUTE_RELEASE as u32 as f32 =>
            {
                // ArduCopter accepts the command whatever the checks then say.
                if let Err(e) = ap.release_parachute() {
                    self.status_text(MavSeverity::MAV_SEVERITY_ALERT, e);
                }
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                self.set_interval(cmd.param1 as u32, cmd.param2)
            }
            _ => {
                self.stats.unsupported_commands += 1;
                MavResult::MAV_RESULT_UNSUPPORTED
            }
        }
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL: interval in µs, −1 off, 0 the default (off here).
    fn set_interval(&mut self, message_id: u32, interval_us: f32) -> MavResult {
        if message_id == ESC_TELEMETRY_5_TO_8_DATA::ID || !STREAMABLE.contains(&message_id) {
            return MavResult::MAV_RESULT_DENIED;
        }
        if !interval_us.is_finite() || (interval_us > 0.0 && (interval_us as u64) < MIN_INTERVAL_US)
        {
            // A refused request leaves the stream as it was.
            return MavResult::MAV_RESULT_DENIED;
        }
        self.streams.retain(|s| s.message_id != message_id);
        if interval_us <= 0.0 {
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        self.streams.push(Stream {
            message_id,
            interval_us: interval_us as u64,
            next_due_us: 0,
        });
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// Emits what is due at `now_us`: heartbeat, requested streams, the parameter list, texts.
    pub fn poll(&mut self, now_us: u64, ap: &dyn Autopilot, out: &mut Vec<MavMessage>) {
        if now_us >= self.next_heartbeat_us {
            self.next_heartbeat_us = now_us + HEARTBEAT_INTERVAL_US;
            out.push(self.heartbeat(ap));
        }
        let mut snapshot: Option<VehicleSnapshot> = None;
        for i in 0..self.streams.len() {
            let s = self.streams[i];
            if now_us < s.next_due_us {
                continue;
            }
            // Stay on the requested grid; after a stall, restart from now instead of bursting.
            let next = s.next_due_us + s.interval_us;
            self.streams[i].next_due_us = if next <= now_us {
                now_us + s.interval_us
            } else {
                next
            };
            let snap = snapshot.get_or_insert_with(|| ap.snapshot());
            telemetry(s.message_id, snap, self.motor_count, out);
        }
        if let Some(start) = self.param_stream_next {
            let count = ap.param_count();
            let end = (start + PARAMS_PER_POLL).min(count);
            out.extend((start..end).filter_map(|i| param_value(ap, i)));
            self.param_stream_next = (end < count).then_some(end);
        }
        if self.peer_seen {
            while let Some((severity, text)) = self.pending_text.pop_front() {
                out.push(statustext(severity, &text));
            }
        }
    }

    fn heartbeat(&self, ap: &dyn Autopilot) -> MavMessage {
        let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
        if ap.armed() {
            base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: ap.mode().custom_mode(),
            mavtype: match self.motor_count {
                4 => MavType::MAV_TYPE_QUADROTOR,
                6 => MavType::MAV_TYPE_HEXAROTOR,
                8 => MavType::MAV_TYPE_OCTOROTOR,
                _ => MavType::MAV_TYPE_GENERIC,
            },
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode,
            system_status: if ap.armed() {
                MavState::MAV_STATE_ACTIVE
            } else {
                MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        })
    }
}

fn param_value(ap: &dyn Autopilot, index: usize) -> Option<MavMessage> {
    let (name, value) = ap.param_at(index)?;
    Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value: value,
        param_count: ap.param_count().min(usize::from(u16::MAX)) as u16,
        param_index: index as u16,
        param_id: name.as_str().into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }))
}

fn guided_target(t: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> GuidedTarget {
    let m = t.type_mask;
    let ignored = |a, b, c| m.contains(a) || m.contains(b) || m.contains(c);
    let v3 = |x: f32, y: f32, z: f32| Vector3::new(f64::from(x), f64::from(y), f64::from(z));
    let finite = |v: Vector3<f64>| v.iter().all(|c| c.is_finite()).then_some(v);
    GuidedTarget {
        position_ned_m: (!ignored(
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE,
        ))
        .then(|| v3(t.x, t.y, t.z))
        .and_then(finite),
        velocity_ned_mps: (!ignored(
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
        ))
        .then(|| v3(t.vx, t.vy, t.vz))
        .and_then(finite),
        accel_ned_mps2: (!ignored(
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE,
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
        ))
        .then(|| v3(t.afx, t.afy, t.afz))
        .and_then(finite),
        yaw_rad: (!m.contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE)
            && t.yaw.is_finite())
        .then_some(f64::from(t.yaw)),
        yaw_rate_radps: (!m
            .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
            && t.yaw_rate.is_finite())
        .then_some(f64::from(t.yaw_rate)),
    }
}

/// Builds the telemetry message `message_id` from a snapshot, as ArduCopter fills it.
pub fn telemetry(
    message_id: u32,
    s: &VehicleSnapshot,
    motor_count: usize,
    out: &mut Vec<MavMessage>,
) {
    let time_boot_ms = (s.time_us / 1000) as u32;
    let (roll, pitch, yaw) = s.attitude.euler_angles();
    let g = s.gyro_body_radps.cast::<f32>();
    match message_id {
        HIGHRES_IMU_DATA::ID => {
            let a = s.specific_force_body_mps2.cast::<f32>();
            out.push(MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: s.time_us,
                xacc: a.x,
                yacc: a.y,
                zacc: a.z,
                xgyro: g.x,
                ygyro: g.y,
                zgyro: g.z,
                fields_updated: HighresImuUpdatedFlags::from_bits_truncate(0x3F),
                ..Default::default()
            }));
        }
        ATTITUDE_DATA::ID => out.push(MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms,
            roll: roll as f32,
            pitch: pitch as f32,
            yaw: yaw as f32,
            rollspeed: g.x,
            pitchspeed: g.y,
            yawspeed: g.z,
        })),
        ATTITUDE_QUATERNION_DATA::ID => {
            let q = s.attitude.quaternion();
            out.push(MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                time_boot_ms,
                q1: q.w as f32,
                q2: q.i as f32,
                q3: q.j as f32,
                q4: q.k as f32,
                rollspeed: g.x,
                pitchspeed: g.y,
                yawspeed: g.z,
                repr_offset_q: [0.0; 4],
            }));
        }
        LOCAL_POSITION_NED_DATA::ID => {
            let (p, v) = (
                s.position_ned_m.cast::<f32>(),
                s.velocity_ned_mps.cast::<f32>(),
            );
            out.push(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms,
                x: p.x,
                y: p.y,
                z: p.z,
                vx: v.x,
                vy: v.y,
                vz: v.z,
            }));
        }
        SERVO_OUTPUT_RAW_DATA::ID => {
            let pwm = |i: usize| s.servo_pwm_us.get(i).copied().unwrap_or(0);
            out.push(MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
                time_usec: s.time_us as u32,
                servo1_raw: pwm(0),
                servo2_raw: pwm(1),
                servo3_raw: pwm(2),
                servo4_raw: pwm(3),
                servo5_raw: pwm(4),
                servo6_raw: pwm(5),
                servo7_raw: pwm(6),
                servo8_raw: pwm(7),
                port: 0,
                servo9_raw: pwm(8),
                servo10_raw: pwm(9),
                servo11_raw: pwm(10),
                servo12_raw: pwm(11),
                servo13_raw: pwm(12),
                servo14_raw: pwm(13),
                servo15_raw: pwm(14),
                servo16_raw: pwm(15),
            }));
        }
        ESC_TELEMETRY_1_TO_4_DATA::ID => {
            let rpm = |i: usize| -> u16 {
                s.motor_rpm
                    .as_ref()
                    .and_then(|r| r.get(i))
                    .map_or(0, |&v| v.clamp(0.0, f64::from(u16::MAX)) as u16)
            };
            let block = |first: usize| {
                let r = [rpm(first), rpm(first + 1), rpm(first + 2), rpm(first + 3)];
                let count = [u16::from(s.motor_rpm.is_some()); 4];
                (r, count)
            };
            let (r, count) = block(0);
            out.push(MavMessage::ESC_TELEMETRY_1_TO_4(
                ESC_TELEMETRY_1_TO_4_DATA {
                    rpm: r,
                    count,
                    ..Default::default()
                },
            ));
            if motor_count > 4 {
                let (r, count) = block(4);
                out.push(MavMessage::ESC_TELEMETRY_5_TO_8(
                    ESC_TELEMETRY_5_TO_8_DATA {
                        rpm: r,
                        count,
                        ..Default::default()
                    },
                ));
            }
        }
        SYS_STATUS_DATA::ID => out.push(MavMessage::SYS_STATUS(SYS_STATUS_DATA::default())),
        _ => {}
    }
}
