//! The ground station on SERIAL0: commands the flight and records what the vehicle itself
//! reports (its truth), every sample stamped with the vehicle's clock.

use std::io::Write;
use std::net::{Shutdown, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, MavlinkReader};

/// The autopilot's own component. Anything else on this link was routed from another link
/// (the companion's HEARTBEAT and STATUSTEXT come from 191) and is not the vehicle's state.
pub const AUTOPILOT: u8 = 1;
pub const COMPANION: u8 = 191;
const GCS_SYSTEM: u8 = 255;
const GCS_COMPONENT: u8 = 190;
const COPTER_GUIDED: u32 = 4;

#[derive(Clone, Copy, Debug)]
pub struct Attitude {
    pub t_ms: u64,
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

#[derive(Clone, Copy, Debug)]
pub struct Position {
    pub t_ms: u64,
    pub ned: [f64; 3],
    pub vel: [f64; 3],
}

#[derive(Clone, Debug)]
pub struct Text {
    /// Vehicle time of the last telemetry before it and of the first after it: the text was
    /// queued between the two (one link, one order).
    pub after_ms: u64,
    pub before_ms: Option<u64>,
    pub component: u8,
    pub severity: MavSeverity,
    pub text: String,
}

#[derive(Clone, Debug)]
pub struct ParamEcho {
    pub after_ms: u64,
    pub before_ms: Option<u64>,
    pub name: String,
    pub value: f32,
}

#[derive(Clone, Copy, Debug)]
pub struct Servo {
    pub t_ms: u64,
    pub pwm: [u16; 8],
}

#[derive(Default)]
pub struct Truth {
    /// Latest vehicle time from a time-stamped message of the autopilot.
    pub now_ms: u64,
    pub attitude: Vec<Attitude>,
    pub position: Vec<Position>,
    /// (time, altitude above home in m) from GLOBAL_POSITION_INT.
    pub altitude: Vec<(u64, f64)>,
    pub servo: Vec<Servo>,
    pub texts: Vec<Text>,
    pub params: Vec<ParamEcho>,
    pub acks: Vec<(MavCmd, MavResult, u64)>,
    pub armed: bool,
    pub custom_mode: u32,
    pub heartbeats: u64,
    pub companion_heartbeats: u64,
    /// TUNNEL messages the autopilot sent on this link (its scripts' replies): vehicle time,
    /// target system, target component.
    pub tunnels: Vec<(u64, u8, u8)>,
}

impl Truth {
    fn stamp(&mut self, t_ms: u64) {
        self.now_ms = self.now_ms.max(t_ms);
        for t in self.texts.iter_mut().rev() {
            if t.before_ms.is_some() {
                break;
            }
            t.before_ms = Some(t_ms);
        }
        for p in self.params.iter_mut().rev() {
            if p.before_ms.is_some() {
                break;
            }
            p.before_ms = Some(t_ms);
        }
    }

    fn record(&mut self, h: &MavHeader, m: &MavMessage) {
        if h.system_id != 1 {
            return;
        }
        if let MavMessage::STATUSTEXT(s) = m {
            self.texts.push(Text {
                after_ms: self.now_ms,
                before_ms: None,
                component: h.component_id,
                severity: s.severity,
                text: s.text.to_str().unwrap_or_default().to_string(),
            });
            return;
        }
        if h.component_id == COMPANION {
            if let MavMessage::HEARTBEAT(_) = m {
                self.companion_heartbeats += 1;
            }
            return;
        }
        if h.component_id != AUTOPILOT {
            return;
        }
        match m {
            MavMessage::HEARTBEAT(hb) => {
                self.armed = hb
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                self.custom_mode = hb.custom_mode;
                self.heartbeats += 1;
            }
            MavMessage::ATTITUDE(a) => {
                let t = u64::from(a.time_boot_ms);
                self.stamp(t);
                self.attitude.push(Attitude {
                    t_ms: t,
                    roll: f64::from(a.roll),
                    pitch: f64::from(a.pitch),
                    yaw: f64::from(a.yaw),
                });
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                let t = u64::from(p.time_boot_ms);
                self.stamp(t);
                self.position.push(Position {
                    t_ms: t,
                    ned: [p.x, p.y, p.z].map(f64::from),
                    vel: [p.vx, p.vy, p.vz].map(f64::from),
                });
            }
            MavMessage::GLOBAL_POSITION_INT(g) => {
                let t = u64::from(g.time_boot_ms);
                self.stamp(t);
                self.altitude.push((t, f64::from(g.relative_alt) / 1000.0));
            }
            MavMessage::SERVO_OUTPUT_RAW(s) if s.port == 0 => {
                let t = u64::from(s.time_usec) / 1000;
                self.stamp(t);
                self.servo.push(Servo {
                    t_ms: t,
                    pwm: [
                        s.servo1_raw,
                        s.servo2_raw,
                        s.servo3_raw,
                        s.servo4_raw,
                        s.servo5_raw,
                        s.servo6_raw,
                        s.servo7_raw,
                        s.servo8_raw,
                    ],
                });
            }
            MavMessage::PARAM_VALUE(p) => self.params.push(ParamEcho {
                after_ms: self.now_ms,
                before_ms: None,
                name: p.param_id.to_str().unwrap_or_default().to_string(),
                value: p.param_value,
            }),
            MavMessage::COMMAND_ACK(a) => self.acks.push((a.command, a.result, self.now_ms)),
            MavMessage::TUNNEL(t) => {
                self.tunnels
                    .push((self.now_ms, t.target_system, t.target_component))
            }
            _ => {}
        }
    }

    pub fn texts_from(&self, component: u8, containing: &str, since_ms: u64) -> Vec<Text> {
        self.texts
            .iter()
            .filter(|t| t.component == component && t.after_ms >= since_ms)
            .filter(|t| t.text.contains(containing))
            .cloned()
            .collect()
    }
}

pub const LINE_ACCEL_MSS: f64 = 1.5;

/// What the setpoint thread streams, evaluated on the vehicle's clock.
#[derive(Clone, Copy, Debug)]
pub enum Setpoint {
    /// Hold a NED point with a heading.
    Hold { ned: [f64; 3], yaw: f64 },
    /// Fly a straight line from `ned` at `t0_ms`, speeding up at `LINE_ACCEL_MSS` to `vel`.
    /// Sent as a velocity only: ArduCopter 4.7 GUIDED given position and velocity together
    /// flew this line at 10 m/s for a 6 m/s target. Its velocity controller still carries a
    /// position target along, so it corrects cross-track error; `at` gives the planned point
    /// for measuring that error.
    Line {
        ned: [f64; 3],
        vel: [f64; 3],
        t0_ms: u64,
        yaw: f64,
    },
}

impl Setpoint {
    pub fn at(&self, t_ms: u64) -> ([f64; 3], [f64; 3], f64) {
        match *self {
            Setpoint::Hold { ned, yaw } => (ned, [0.0; 3], yaw),
            Setpoint::Line {
                ned,
                vel,
                t0_ms,
                yaw,
            } => {
                let dt = t_ms.saturating_sub(t0_ms) as f64 / 1000.0;
                let speed = (0..3).map(|i| vel[i] * vel[i]).sum::<f64>().sqrt();
                let ramp = speed / LINE_ACCEL_MSS;
                // Distance along the line and speed now, as fractions of the full-speed motion.
                let (dist, frac) = if dt < ramp {
                    (0.5 * LINE_ACCEL_MSS * dt * dt / speed.max(1e-9), dt / ramp)
                } else {
                    (dt - 0.5 * ramp, 1.0)
                };
                (
                    [0, 1, 2].map(|i| ned[i] + vel[i] * dist),
                    vel.map(|v| v * frac),
                    yaw,
                )
            }
        }
    }
}

struct Shared {
    stream: Mutex<(TcpStream, u8)>,
    truth: Mutex<Truth>,
    setpoint: Mutex<Option<Setpoint>>,
    stop: AtomicBool,
}

pub struct Gcs {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
    pub speedup: f64,
    label: String,
}

impl Gcs {
    /// Connects to SERIAL0, retrying while SITL starts, and raises the truth streams.
    pub fn connect(port: u16, speedup: f64, label: &str) -> Gcs {
        let deadline = Instant::now() + Duration::from_secs(30);
        let stream = loop {
            match TcpStream::connect(("127.0.0.1", port)) {
                Ok(s) => break s,
                Err(e) if Instant::now() > deadline => {
                    panic!("[{label}] SITL SERIAL0 on port {port} never accepted: {e}")
                }
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
        };
        stream.set_nodelay(true).unwrap();
        let reader = stream.try_clone().unwrap();
        let shared = Arc::new(Shared {
            stream: Mutex::new((stream, 0)),
            truth: Mutex::new(Truth::default()),
            setpoint: Mutex::new(None),
            stop: AtomicBool::new(false),
        });
        let mut threads = Vec::new();
        let s = shared.clone();
        threads.push(std::thread::spawn(move || {
            let mut r = MavlinkReader::new(reader);
            while !s.stop.load(Ordering::Relaxed) {
                match r.read_any_message::<MavMessage>() {
                    Ok((h, m)) => s
                        .truth
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .record(&h, &m),
                    Err(mavlink::error::MessageReadError::Io(_)) => break,
                    Err(_) => {}
                }
            }
        }));
        let s = shared.clone();
        // A GCS heartbeat once a second makes ArduPilot treat this link as a ground station
        // (it sends STATUSTEXT only to links that speak); setpoints at 20 Hz of vehicle time
        // keep GUIDED from timing out and move the line target smoothly.
        threads.push(std::thread::spawn(move || {
            let mut last_hb = Instant::now() - Duration::from_secs(2);
            let period = Duration::from_secs_f64(0.05 / speedup);
            while !s.stop.load(Ordering::Relaxed) {
                if last_hb.elapsed() >= Duration::from_secs(1) {
                    last_hb = Instant::now();
                    send_on(&s, &gcs_heartbeat());
                }
                let sp = *s.setpoint.lock().unwrap_or_else(|e| e.into_inner());
                if let Some(sp) = sp {
                    let now = s.truth.lock().unwrap_or_else(|e| e.into_inner()).now_ms;
                    send_on(&s, &setpoint_message(&sp, now));
                }
                std::thread::sleep(period);
            }
        }));
        let gcs = Gcs {
            shared,
            threads,
            speedup,
            label: label.to_string(),
        };
        gcs.wait_wall(Duration::from_secs(30), "the first HEARTBEAT", |t| {
            t.heartbeats > 0
        });
        gcs
    }

    pub fn truth(&self) -> std::sync::MutexGuard<'_, Truth> {
        self.shared.truth.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn now_ms(&self) -> u64 {
        self.truth().now_ms
    }

    pub fn send(&self, m: &MavMessage) {
        send_on(&self.shared, m);
    }

    /// Sends from other ids on this link, as anything on a ground-station link can.
    pub fn send_as(&self, system: u8, component: u8, m: &MavMessage) {
        send_from(&self.shared, system, component, m);
    }

    pub fn set_setpoint(&self, sp: Option<Setpoint>) {
        *self
            .shared
            .setpoint
            .lock()
            .unwrap_or_else(|e| e.into_inner()) = sp;
    }

    /// Waits on the wall clock (for things that happen before the vehicle clock runs).
    fn wait_wall(&self, limit: Duration, what: &str, mut ok: impl FnMut(&Truth) -> bool) {
        let deadline = Instant::now() + limit;
        while Instant::now() < deadline {
            if ok(&self.truth()) {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        panic!("[{}] no {what} within {limit:?} of wall time", self.label);
    }

    /// Waits until `ok` holds, at most `limit_s` of vehicle time; returns the vehicle time at
    /// which it held. A stalled SITL (vehicle clock frozen) fails on a generous wall limit.
    pub fn wait_for(&self, limit_s: f64, what: &str, mut ok: impl FnMut(&Truth) -> bool) -> u64 {
        let start = self.now_ms();
        let wall = Instant::now() + Duration::from_secs_f64(limit_s / self.speedup * 3.0 + 20.0);
        loop {
            {
                let t = self.truth();
                if ok(&t) {
                    return t.now_ms;
                }
                if t.now_ms > start + (limit_s * 1000.0) as u64 {
                    panic!(
                        "[{}] {what}: not within {limit_s} s of vehicle time (from {:.3} s to {:.3} s)",
                        self.label,
                        start as f64 / 1e3,
                        t.now_ms as f64 / 1e3
                    );
                }
            }
            assert!(
                Instant::now() < wall,
                "[{}] {what}: the vehicle clock stalled at {:.3} s",
                self.label,
                self.now_ms() as f64 / 1e3
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Lets `s` seconds of vehicle time pass.
    pub fn fly_for(&self, s: f64) -> u64 {
        let until = self.now_ms() + (s * 1000.0) as u64;
        self.wait_for(s + 1.0, "time to pass", |t| t.now_ms >= until)
    }

    pub fn command(&self, cmd: MavCmd, p: [f32; 7]) -> MavResult {
        for _ in 0..5 {
            let since = self.truth().acks.len();
            self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p[0],
                param2: p[1],
                param3: p[2],
                param4: p[3],
                param5: p[4],
                param6: p[5],
                param7: p[6],
                command: cmd,
                target_system: 1,
                target_component: AUTOPILOT,
                confirmation: 0,
            }));
            let deadline = Instant::now() + Duration::from_secs_f64(1.0 / self.speedup + 0.5);
            while Instant::now() < deadline {
                if let Some(&(_, r, _)) = self.truth().acks[since..]
                    .iter()
                    .find(|(c, _, _)| *c == cmd)
                {
                    return r;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        panic!("[{}] no COMMAND_ACK for {cmd:?}", self.label);
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL on this link; the vehicle must accept.
    pub fn stream(&self, msg_id: u32, hz: f64) {
        let r = self.command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [msg_id as f32, (1e6 / hz) as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert_eq!(
            r,
            MavResult::MAV_RESULT_ACCEPTED,
            "[{}] message {msg_id} at {hz} Hz refused",
            self.label
        );
    }

    /// The truth streams, as fast as ArduPilot allows for several at once.
    pub fn record_truth(&self) {
        self.stream(30, 200.0); // ATTITUDE
        self.stream(32, 100.0); // LOCAL_POSITION_NED
        self.stream(33, 50.0); // GLOBAL_POSITION_INT
        self.stream(36, 100.0); // SERVO_OUTPUT_RAW
    }

    /// PARAM_SET as a ground station does it; returns the echo, whose neighbouring telemetry
    /// bounds when the vehicle took the value.
    pub fn param_set(&self, name: &str, value: f32) -> ParamEcho {
        for _ in 0..5 {
            let since = self.truth().params.len();
            self.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: value,
                target_system: 1,
                target_component: AUTOPILOT,
                param_id: name.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }));
            let deadline = Instant::now() + Duration::from_secs_f64(1.0 / self.speedup + 0.5);
            while Instant::now() < deadline {
                let found = self.truth().params[since..]
                    .iter()
                    .find(|p| p.name == name && p.value == value)
                    .cloned();
                if let Some(p) = found {
                    return p;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        panic!("[{}] {name} = {value} was never echoed", self.label);
    }

    /// The vehicle's value of a parameter, `None` if it does not answer (no such parameter).
    pub fn param_get(&self, name: &str) -> Option<f32> {
        for _ in 0..3 {
            let since = self.truth().params.len();
            self.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: 1,
                target_component: AUTOPILOT,
                param_id: name.into(),
            }));
            let deadline = Instant::now() + Duration::from_secs_f64(1.0 / self.speedup + 0.5);
            while Instant::now() < deadline {
                let found = self.truth().params[since..]
                    .iter()
                    .find(|p| p.name == name)
                    .map(|p| p.value);
                if found.is_some() {
                    return found;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        None
    }

    pub fn guided(&self) {
        let r = self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, COPTER_GUIDED as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert_eq!(
            r,
            MavResult::MAV_RESULT_ACCEPTED,
            "[{}] GUIDED refused",
            self.label
        );
        self.wait_for(5.0, "GUIDED in the HEARTBEAT", |t| {
            t.custom_mode == COPTER_GUIDED
        });
    }

    /// GUIDED arms once the EKF has an origin but refuses the take-off until it uses GPS.
    pub fn wait_gps(&self, limit_s: f64) -> u64 {
        self.wait_for(limit_s, "the EKF using GPS", |t| {
            t.texts
                .iter()
                .any(|x| x.component == AUTOPILOT && x.text.contains("is using GPS"))
        })
    }

    /// Arms as soon as the pre-arm checks pass (after a wipe the EKF needs ~40 s of GPS);
    /// returns the vehicle time of arming. Panics with the vehicle's last PreArm complaint.
    pub fn arm_when_ready(&self, limit_s: f64) -> u64 {
        let start = self.now_ms();
        self.wait_gps(limit_s);
        loop {
            let r = self.command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            );
            if r == MavResult::MAV_RESULT_ACCEPTED {
                return self.wait_for(3.0, "armed in the HEARTBEAT", |t| t.armed);
            }
            if self.now_ms() > start + (limit_s * 1000.0) as u64 {
                let t = self.truth();
                let complaints: Vec<&str> = t
                    .texts
                    .iter()
                    .filter(|x| {
                        x.text.contains("PreArm")
                            || x.text.contains("Arm:")
                            || x.text.contains("Lua")
                    })
                    .map(|x| x.text.as_str())
                    .collect();
                panic!(
                    "[{}] not armed within {limit_s} s of vehicle time; the vehicle said {:?}",
                    self.label,
                    &complaints[complaints.len().saturating_sub(6)..]
                );
            }
            self.fly_for(1.0);
        }
    }

    /// Take-off in GUIDED and wait until the climb is done; returns the hold point.
    pub fn takeoff(&self, alt_m: f64) -> [f64; 3] {
        // Right after arming ArduCopter can refuse (motors still spooling); it accepts a
        // moment later. Refused for 10 s of vehicle time is a failure.
        let first = self.now_ms();
        loop {
            let r = self.command(
                MavCmd::MAV_CMD_NAV_TAKEOFF,
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt_m as f32],
            );
            if r == MavResult::MAV_RESULT_ACCEPTED {
                break;
            }
            let (now, armed, mode) = {
                let t = self.truth();
                (t.now_ms, t.armed, t.custom_mode)
            };
            assert!(
                now < first + 10_000,
                "[{}] take-off refused ({r:?}), armed {armed}, mode {mode}",
                self.label
            );
            self.fly_for(0.5);
        }
        self.wait_for(30.0, "the take-off altitude", |t| {
            t.position.last().is_some_and(|p| -p.ned[2] > alt_m - 0.3)
        });
        let p = self.truth().position.last().unwrap().ned;
        let hold = [p[0], p[1], -alt_m];
        let yaw = self.truth().attitude.last().unwrap().yaw;
        self.set_setpoint(Some(Setpoint::Hold { ned: hold, yaw }));
        self.fly_for(3.0);
        hold
    }

    /// The recorded truth as CSV and text beside the SITL's own files (kept on failure).
    pub fn save(&self, dir: &std::path::Path) {
        use std::fmt::Write as _;
        let t = self.truth();
        let mut a = String::from("t_ms,roll_deg,pitch_deg,yaw_deg\n");
        for x in &t.attitude {
            let _ = writeln!(
                a,
                "{},{:.3},{:.3},{:.3}",
                x.t_ms,
                x.roll.to_degrees(),
                x.pitch.to_degrees(),
                x.yaw.to_degrees()
            );
        }
        let mut p = String::from("t_ms,n,e,d,vn,ve,vd\n");
        for x in &t.position {
            let _ = writeln!(
                p,
                "{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3}",
                x.t_ms, x.ned[0], x.ned[1], x.ned[2], x.vel[0], x.vel[1], x.vel[2]
            );
        }
        let mut s = String::new();
        for x in &t.texts {
            let _ = writeln!(
                s,
                "{} {:?} [{}] {}",
                x.after_ms, x.before_ms, x.component, x.text
            );
        }
        for x in &t.params {
            let _ = writeln!(
                s,
                "{} {:?} PARAM {} = {}",
                x.after_ms, x.before_ms, x.name, x.value
            );
        }
        let _ = std::fs::write(dir.join("truth-attitude.csv"), a);
        let _ = std::fs::write(dir.join("truth-position.csv"), p);
        let _ = std::fs::write(dir.join("truth-texts.txt"), s);
    }

    pub fn position(&self) -> [f64; 3] {
        self.truth().position.last().unwrap().ned
    }
}

fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn setpoint_message(sp: &Setpoint, now_ms: u64) -> MavMessage {
    let (p, v, yaw) = sp.at(now_ms);
    let position = match sp {
        Setpoint::Hold { .. } => PositionTargetTypemask::empty(),
        Setpoint::Line { .. } => {
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE
        }
    };
    let ignore = position
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: now_ms as u32,
        x: p[0] as f32,
        y: p[1] as f32,
        z: p[2] as f32,
        vx: v[0] as f32,
        vy: v[1] as f32,
        vz: v[2] as f32,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: yaw as f32,
        yaw_rate: 0.0,
        type_mask: ignore,
        target_system: 1,
        target_component: AUTOPILOT,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

fn send_on(s: &Shared, m: &MavMessage) {
    send_from(s, GCS_SYSTEM, GCS_COMPONENT, m);
}

fn send_from(s: &Shared, system: u8, component: u8, m: &MavMessage) {
    let mut g = s.stream.lock().unwrap_or_else(|e| e.into_inner());
    let seq = g.1;
    g.1 = seq.wrapping_add(1);
    let header = MavHeader {
        system_id: u32::from(system),
        component_id: component,
        sequence: seq,
    };
    let mut buf = Vec::with_capacity(300);
    mavlink::write_v2_msg(&mut buf, header, m).unwrap();
    let _ = g.0.write_all(&buf);
}

impl Drop for Gcs {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        let _ = self
            .shared
            .stream
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .0
            .shutdown(Shutdown::Both);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}
