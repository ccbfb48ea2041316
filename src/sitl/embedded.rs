//! The embedded default vehicle as `nfft sim` serves it: the closed-loop simulator, the real
//! `lua/` scripts in the ArduPilot API stand-in, and what ArduCopter adds around them (arming,
//! modes, take-off and landing, parameters, SIM_ENGINE_* failures).
//!
//! One owner for each piece of state: the simulator owns the physics and the flight controller,
//! the script host owns the parameters and what the scripts set; this type only carries values
//! between them once per step, in the direction ArduPilot does (scripts → mixer and position
//! controller; vehicle state → scripts).

use std::path::Path;

use mavlink::dialects::ardupilotmega::{MavMessage, MavSeverity};
use mavlink::MavHeader;
use nalgebra::Vector3;

use super::autopilot::{Autopilot, CopterMode, GuidedTarget, VehicleSnapshot};
use super::runner::SimulatedAutopilot;
use crate::model::{FactorTable, Vehicle};
use crate::scripting::{HostError, ScriptHost};
use crate::sim::failure::{FailureEvent, FailureKind};
use crate::sim::fc::parachute_check::{ParachuteCheck, ParachuteCheckInput};
use crate::sim::fc::GuidedCommand;
use crate::sim::{SimVehicle, SimVehicleConfig};

/// ArduCopter's FRAME_CLASS for the dynamic scripting matrix.
pub const FRAME_CLASS_SCRIPTING_DYNAMIC: f32 = 17.0;
/// SERVOn_FUNCTION of motor 1; motor i is 33 + i − 1 (SRV_Channel.h: k_motor1).
pub const SERVO_FUNCTION_MOTOR1: f32 = 33.0;
/// LAND descends at this rate (ArduCopter LAND_SPEED default, 50 cm/s), and disarms on touchdown.
const LAND_SPEED_MPS: f64 = 0.5;
/// Cd·A of the stand-in canopy, m²: about 4 m/s of descent for a 1.5 kg quad.
const PARACHUTE_DRAG_AREA_M2: f64 = 1.5;
const TOUCHDOWN_ALT_M: f64 = 0.05;

#[derive(Debug, thiserror::Error)]
pub enum EmbeddedError {
    #[error(transparent)]
    Host(#[from] HostError),
}

pub struct EmbeddedVehicle {
    sim: SimVehicle,
    host: ScriptHost,
    motor_count: usize,
    armed: bool,
    /// A released parachute: disarmed, but falling under the canopy until it lands.
    parachute: bool,
    /// When the released canopy opens (AP_Parachute moves its servo CHUTE_DELAY_MS after the
    /// release), vehicle ms.
    canopy_due_ms: Option<u64>,
    parachute_check: ParachuteCheck,
    mode: CopterMode,
    /// Simulated time spent disarmed, while the physics is frozen on the ground.
    idle_us: u64,
    last_script_ms: u64,
    last_table: Option<FactorTable>,
    /// The script's last `set_posvelaccel_offset` call already handed to the controller.
    last_offset: Option<crate::scripting::state::OffsetState>,
    texts_forwarded: usize,
    floats_forwarded: usize,
    outgoing: Vec<MavMessage>,
    texts: Vec<(MavSeverity, String)>,
    landing: bool,
}

impl EmbeddedVehicle {
    /// A vehicle on the ground at the origin, disarmed, in GUIDED, with the scripts in
    /// `scripts_dir` loaded and `parm_files` applied on top of ArduCopter-like defaults, as
    /// SITL's `-w --defaults` does: lines for the scripts' own parameters are ignored (see
    /// [`ScriptHost::ignored_defaults`]); set those with [`Autopilot::param_set`] afterwards. A
    /// script that fails at load is reported in the GCS texts and the vehicle still boots.
    pub fn new(
        vehicle: Vehicle,
        mut cfg: SimVehicleConfig,
        scripts_dir: Option<&Path>,
        parm_files: &[&Path],
        scripting_serial: Option<u8>,
    ) -> Result<EmbeddedVehicle, EmbeddedError> {
        cfg.start_position_ned_m = Vector3::zeros();
        let motor_count = vehicle.motor_count();
        let host = ScriptHost::new()?;
        for (name, value) in default_params(&vehicle) {
            host.set_param(&name, value);
        }
        for path in parm_files {
            host.load_parm_file(path)?;
        }
        if let Some(instance) = scripting_serial {
            host.add_serial_port(instance);
        }
        // One MAVLink link (the endpoint's); what the scripts send on it is taken every
        // script step, which empties its TX buffer as a TCP link's timer tick does on SITL.
        host.state_mut().mavlink.channels = 1;
        let sim = SimVehicle::new(vehicle, cfg);
        let mut ev = EmbeddedVehicle {
            sim,
            host,
            motor_count,
            armed: false,
            mode: CopterMode::Guided,
            idle_us: 0,
            last_script_ms: 0,
            last_table: None,
            last_offset: None,
            texts_forwarded: 0,
            floats_forwarded: 0,
            outgoing: Vec::new(),
            texts: Vec::new(),
            landing: false,
            parachute: false,
            canopy_due_ms: None,
            parachute_check: ParachuteCheck::default(),
        };
        if let Some(dir) = scripts_dir {
            ev.host.load_dir(dir)?;
        }
        ev.sync_scripts();
        Ok(ev)
    }

    pub fn sim(&self) -> &SimVehicle {
        &self.sim
    }

    /// Follows `tr` in GUIDED from now on, as a stream of position and velocity targets would.
    pub fn fly_trajectory(&mut self, tr: crate::sim::Trajectory) {
        self.sim.set_trajectory(tr);
    }

    pub fn host(&self) -> &ScriptHost {
        &self.host
    }

    /// Bytes arriving on the scripting serial port (the channel's UART transport).
    pub fn serial_push(&self, instance: u8, bytes: &[u8]) -> Result<usize, HostError> {
        self.host.serial_push(instance, bytes)
    }

    pub fn serial_take(&self, instance: u8) -> Result<Vec<u8>, HostError> {
        self.host.serial_take(instance)
    }

    fn now_ms(&self) -> u64 {
        self.time_us_total() / 1000
    }

    fn time_us_total(&self) -> u64 {
        self.sim.time_us() + self.idle_us
    }

    /// Whether a parachute has been released (by command or by the crash check).
    pub fn parachute_released(&self) -> bool {
        self.parachute
    }

    /// The physics runs while armed, and after a parachute release until the ground.
    pub fn in_air(&self) -> bool {
        self.armed || (self.parachute && !self.sim.sim().on_ground())
    }

    /// Copter::parachute_release: announced, motors disarmed now, the canopy after
    /// CHUTE_DELAY_MS.
    fn parachute_release(&mut self) {
        self.texts
            .push((MavSeverity::MAV_SEVERITY_INFO, "Parachute: Released".into()));
        self.sim.stop_motors();
        self.armed = false;
        self.parachute = true;
        let delay = self
            .param("CHUTE_DELAY_MS")
            .unwrap_or(500.0)
            .clamp(0.0, 5000.0);
        self.canopy_due_ms = Some(self.now_ms() + delay as u64);
    }

    /// ArduCopter's own release on loss of control, each loop (fc/parachute_check.rs).
    fn check_parachute(&mut self) {
        // Most vehicles have none: no telemetry to read every loop for it.
        let enabled = self.param("CHUTE_ENABLED").unwrap_or(0.0) == 1.0;
        if !enabled {
            return;
        }
        let t = self.sim.telemetry();
        let input = ParachuteCheckInput {
            enabled,
            armed: self.armed,
            acro_or_flip: false,
            landed: self.sim.sim().on_ground(),
            altitude_m: -t.position_ned_m.z,
            alt_min_m: f64::from(self.param("CHUTE_ALT_MIN").unwrap_or(10.0)),
            att_error_rad: self.sim.fc().attitude.att_error_angle_rad(),
        };
        if self.parachute_check.update(&input, 1.0 / self.sim.dt_s()) {
            self.parachute_release();
        }
    }

    fn param(&self, name: &str) -> Option<f32> {
        self.host.state().param(name)
    }

    /// Moves what the scripts set into the vehicle, and the vehicle's state into the scripts.
    fn sync_scripts(&mut self) {
        let table = self.host.state().motors.table();
        if table.is_some() && table != self.last_table {
            if let Some(t) = table {
                if self.sim.set_factor_table(t) {
                    self.last_table = table;
                }
            }
        }
        // One controller call per script call: AC_PosControl advances and times out the
        // target itself between calls.
        let offset = self.host.state().offset;
        if let Some(o) = offset.filter(|_| offset != self.last_offset) {
            let v = |a: [f32; 3]| Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]));
            self.sim
                .set_posvelaccel_offset(v(o.pos_ned_m), v(o.vel_ned_ms), v(o.accel_ned_mss));
            self.last_offset = offset;
        }
        let mut forced = [None; crate::model::MAX_MOTORS];
        for (chan, pwm) in self.host.state().active_overrides() {
            if let Some(slot) = forced.get_mut(usize::from(chan)) {
                *slot = Some(f64::from(pwm));
            }
        }
        for (i, f) in forced.iter().enumerate().take(self.motor_count) {
            self.sim.set_pwm_override(i, *f);
        }
        let st = self.host.state();
        for t in st.gcs.iter().skip(self.texts_forwarded) {
            self.texts.push((severity(t.severity), t.text.clone()));
        }
        self.texts_forwarded = st.gcs.len();
        // NAMED_VALUE_FLOAT goes out as the firmware sends it, to every link.
        for n in st.named_floats.iter().skip(self.floats_forwarded) {
            self.outgoing.push(MavMessage::NAMED_VALUE_FLOAT(
                mavlink::dialects::ardupilotmega::NAMED_VALUE_FLOAT_DATA {
                    time_boot_ms: n.time_ms as u32,
                    value: n.value,
                    name: n.name.as_str().into(),
                },
            ));
        }
        self.floats_forwarded = st.named_floats.len();
        drop(st);
        for sent in self.host.mavlink_take() {
            match crate::scripting::mavlink_struct::decode_sent(sent.msgid, &sent.payload) {
                Ok(m) => self.outgoing.push(m),
                Err(e) => self.texts.push((
                    MavSeverity::MAV_SEVERITY_ERROR,
                    format!("Lua mavlink send: {e}"),
                )),
            }
        }
        self.host.state_mut().armed = self.armed;
    }

    /// SIM_ENGINE_FAIL (bitmask of servo outputs) and SIM_ENGINE_MUL, as SITL reads them every
    /// step: the outputs in the mask have their PWM above 1000 µs scaled by the multiplier.
    fn apply_engine_params(&mut self) {
        let mask = self.param("SIM_ENGINE_FAIL").unwrap_or(0.0).max(0.0) as u32;
        let mul = f64::from(self.param("SIM_ENGINE_MUL").unwrap_or(0.0));
        let t = self.sim.time_s();
        let failures = self.sim.failures_mut();
        failures.end_active(t, |k| matches!(k, FailureKind::PwmMultiplier { .. }));
        for i in 0..self.motor_count.min(32) {
            if mask & (1 << i) != 0 {
                failures.push(FailureEvent {
                    motor: i as u8 + 1,
                    start_s: t,
                    end_s: None,
                    kind: FailureKind::PwmMultiplier { multiplier: mul },
                });
            }
        }
    }

    fn frame_checks(&self) -> Result<(), String> {
        let class = self.param("FRAME_CLASS").unwrap_or(0.0);
        if class == FRAME_CLASS_SCRIPTING_DYNAMIC || class == 15.0 {
            for i in 0..self.motor_count {
                let f = self
                    .param(&format!("SERVO{}_FUNCTION", i + 1))
                    .unwrap_or(0.0);
                if f != SERVO_FUNCTION_MOTOR1 + i as f32 {
                    return Err(format!(
                        "PreArm: SERVO{}_FUNCTION must be {} for a scripting frame",
                        i + 1,
                        SERVO_FUNCTION_MOTOR1 as usize + i
                    ));
                }
            }
            if !self.host.state().motors.initialized {
                // ArduCopter's words when Motors_dynamic:init never succeeded (the mixer script
                // failed, overran its budget at load, or is missing).
                return Err("Arm: Motors: Check frame class and type".into());
            }
        }
        Ok(())
    }
}

fn severity(s: u8) -> MavSeverity {
    match s {
        0 => MavSeverity::MAV_SEVERITY_EMERGENCY,
        1 => MavSeverity::MAV_SEVERITY_ALERT,
        2 => MavSeverity::MAV_SEVERITY_CRITICAL,
        3 => MavSeverity::MAV_SEVERITY_ERROR,
        4 => MavSeverity::MAV_SEVERITY_WARNING,
        5 => MavSeverity::MAV_SEVERITY_NOTICE,
        6 => MavSeverity::MAV_SEVERITY_INFO,
        _ => MavSeverity::MAV_SEVERITY_DEBUG,
    }
}

/// What a freshly wiped ArduCopter SITL holds for the parameters the bridge and the scripts
/// read, for this vehicle's output chain. A .parm file loads on top.
fn default_params(v: &Vehicle) -> Vec<(String, f32)> {
    let oc = v.output_chain();
    let mut p: Vec<(String, f32)> = vec![
        ("FRAME_CLASS".into(), FRAME_CLASS_SCRIPTING_DYNAMIC),
        ("FRAME_TYPE".into(), 0.0),
        ("MOT_PWM_MIN".into(), oc.pwm_min_us as f32),
        ("MOT_PWM_MAX".into(), oc.pwm_max_us as f32),
        ("MOT_SPIN_MIN".into(), oc.spin_min as f32),
        ("MOT_SPIN_MAX".into(), oc.spin_max as f32),
        ("MOT_SPIN_ARM".into(), oc.spin_arm as f32),
        ("MOT_THST_EXPO".into(), oc.thrust_expo as f32),
        ("MOT_THST_HOVER".into(), oc.thrust_hover as f32),
        ("SCR_ENABLE".into(), 1.0),
        ("SCR_HEAP_SIZE".into(), 204_800.0),
        ("SIM_ENGINE_FAIL".into(), 0.0),
        // AP_Parachute's defaults: off, and no release below 10 m.
        ("CHUTE_ENABLED".into(), 0.0),
        ("CHUTE_ALT_MIN".into(), 10.0),
        ("CHUTE_DELAY_MS".into(), 500.0),
        ("SIM_ENGINE_MUL".into(), 0.0),
        ("SIM_VIB_MOT_MAX".into(), 250.0),
        ("MAV_SYSID".into(), 1.0),
    ];
    // SERVOn drives motor n, as on ArduCopter's own frames; motors 9-12 are functions 82-85.
    for r in v.rotors() {
        let function = if r.motor <= 8 {
            SERVO_FUNCTION_MOTOR1 + f32::from(r.motor - 1)
        } else {
            82.0 + f32::from(r.motor - 9)
        };
        p.push((format!("SERVO{}_FUNCTION", r.motor), function));
    }
    // ArduPilot has all sixteen SERVOn_FUNCTIONs, 0 (disabled) where nothing is assigned: a
    // ground station or a bridge asking for them gets an answer, not a time-out.
    for n in 1..=16u8 {
        if !v.rotors().iter().any(|r| r.motor == n) {
            p.push((format!("SERVO{n}_FUNCTION"), 0.0));
        }
    }
    // As stored by whoever set the vehicle up: the mixer script reads its nominal layout at
    // boot, so a .parm line (ignored for script parameters on a fresh start) cannot set it.
    if let Some(f) = crate::model::script_frame::script_frame_of(v) {
        p.push(("NFFT_FRAME".into(), f32::from(f.index)));
    }
    p
}

impl Autopilot for EmbeddedVehicle {
    fn arm(&mut self) -> Result<(), String> {
        if self.armed {
            return Ok(());
        }
        self.frame_checks()?;
        self.armed = true;
        self.landing = false;
        let p = self.sim.telemetry().position_ned_m;
        self.sim.set_guided(GuidedCommand {
            position_ned_m: Some(p),
            yaw_rad: Some(0.0),
            ..Default::default()
        });
        self.texts
            .push((MavSeverity::MAV_SEVERITY_INFO, "Arming motors".into()));
        Ok(())
    }

    fn disarm(&mut self) -> Result<(), String> {
        self.armed = false;
        self.landing = false;
        self.texts
            .push((MavSeverity::MAV_SEVERITY_INFO, "Disarming motors".into()));
        Ok(())
    }

    fn armed(&self) -> bool {
        self.armed
    }

    fn release_parachute(&mut self) -> Result<(), String> {
        if self.param("CHUTE_ENABLED").unwrap_or(0.0) != 1.0 {
            return Ok(());
        }
        let height_m = -self.sim.telemetry().position_ned_m.z;
        if !self.armed || self.sim.sim().on_ground() {
            return Err("Parachute: Landed".into());
        }
        let alt_min = f64::from(self.param("CHUTE_ALT_MIN").unwrap_or(10.0));
        if alt_min != 0.0 && height_m < alt_min {
            return Err("Parachute: Too low".into());
        }
        self.parachute_release();
        Ok(())
    }

    fn set_mode(&mut self, mode: CopterMode) -> Result<(), String> {
        match mode {
            CopterMode::Guided | CopterMode::Loiter => {
                // Both hold where the vehicle is until told otherwise.
                let p = self.sim.telemetry().position_ned_m;
                self.sim.set_guided(GuidedCommand {
                    position_ned_m: Some(p),
                    ..Default::default()
                });
                self.landing = false;
            }
            CopterMode::Land => {
                self.landing = true;
                self.sim.set_guided(GuidedCommand {
                    velocity_ned_mps: Some(Vector3::new(0.0, 0.0, LAND_SPEED_MPS)),
                    ..Default::default()
                });
            }
            CopterMode::Stabilize | CopterMode::AltHold => {
                return Err(format!(
                    "Mode change to {} failed: needs an RC transmitter",
                    mode.name()
                ));
            }
        }
        self.mode = mode;
        self.texts.push((
            MavSeverity::MAV_SEVERITY_INFO,
            format!("Mode {}", mode.name()),
        ));
        Ok(())
    }

    fn mode(&self) -> CopterMode {
        self.mode
    }

    fn takeoff(&mut self, altitude_m: f64) -> Result<(), String> {
        if !self.armed {
            return Err("Takeoff: not armed".into());
        }
        if self.mode != CopterMode::Guided {
            return Err("Takeoff: only in GUIDED".into());
        }
        if !(altitude_m > 0.0 && altitude_m < 1000.0) {
            return Err(format!("Takeoff: bad altitude {altitude_m}"));
        }
        let p = self.sim.telemetry().position_ned_m;
        self.sim.set_guided(GuidedCommand {
            position_ned_m: Some(Vector3::new(p.x, p.y, -altitude_m)),
            ..Default::default()
        });
        Ok(())
    }

    fn guided_target(&mut self, t: GuidedTarget) -> Result<(), String> {
        if self.mode != CopterMode::Guided {
            return Err(format!(
                "Guided target ignored: mode is {}",
                self.mode.name()
            ));
        }
        if !self.armed {
            return Err("Guided target ignored: not armed".into());
        }
        self.sim.set_guided(GuidedCommand {
            position_ned_m: t.position_ned_m,
            velocity_ned_mps: t.velocity_ned_mps,
            accel_ned_mps2: t.accel_ned_mps2,
            yaw_rad: t.yaw_rad,
        });
        Ok(())
    }

    fn snapshot(&self) -> VehicleSnapshot {
        let t = self.sim.telemetry();
        let n = t.motor_count;
        let idle_pwm = self.param("MOT_PWM_MIN").unwrap_or(1000.0);
        let servo_pwm_us: Vec<u16> = (0..n)
            .map(|i| {
                if self.armed {
                    t.pwm_us[i].round().clamp(0.0, 65535.0) as u16
                } else {
                    idle_pwm as u16
                }
            })
            .collect();
        let in_air = self.in_air();
        let (specific_force, gyro) = if in_air {
            (t.specific_force_body_mps2, t.gyro_body_radps)
        } else {
            // At rest on the ground the accelerometer reads the ground's push, 1 g up.
            (
                t.attitude.inverse() * Vector3::new(0.0, 0.0, -crate::model::vehicle::GRAVITY_MSS),
                Vector3::zeros(),
            )
        };
        VehicleSnapshot {
            time_us: self.time_us_total(),
            specific_force_body_mps2: specific_force,
            gyro_body_radps: gyro,
            attitude: t.attitude,
            position_ned_m: t.position_ned_m,
            velocity_ned_mps: if in_air {
                t.velocity_ned_mps
            } else {
                Vector3::zeros()
            },
            servo_pwm_us,
            motor_rpm: t.rpm.map(|r| {
                r[..n]
                    .iter()
                    .map(|&v| if self.armed { v } else { 0.0 })
                    .collect()
            }),
        }
    }

    fn param_count(&self) -> usize {
        self.host.state().params.len()
    }

    fn param_at(&self, index: usize) -> Option<(String, f32)> {
        self.host
            .state()
            .params
            .iter()
            .nth(index)
            .map(|(k, v)| (k.clone(), *v))
    }

    fn param_index(&self, name: &str) -> Option<usize> {
        self.host.state().params.keys().position(|k| k == name)
    }

    fn param_set(&mut self, name: &str, value: f32) -> bool {
        if self.param(name).is_none() || !value.is_finite() {
            return false;
        }
        self.host.set_param(name, value);
        if name.starts_with("SIM_ENGINE_") {
            self.apply_engine_params();
        }
        true
    }
}

impl SimulatedAutopilot for EmbeddedVehicle {
    fn dt_s(&self) -> f64 {
        self.sim.dt_s()
    }

    fn step(&mut self) {
        if self.in_air() {
            self.sim.step();
            if self.armed {
                self.check_parachute();
            }
            if self.canopy_due_ms.is_some_and(|t| self.now_ms() >= t) {
                self.canopy_due_ms = None;
                self.sim.open_canopy(PARACHUTE_DRAG_AREA_M2);
            }
            if self.landing && self.sim.telemetry().position_ned_m.z > -TOUCHDOWN_ALT_M {
                let _ = self.disarm();
                self.texts
                    .push((MavSeverity::MAV_SEVERITY_INFO, "Land complete".into()));
            }
        } else {
            self.idle_us += (self.sim.dt_s() * 1e6).round() as u64;
        }
        let now_ms = self.now_ms();
        if now_ms != self.last_script_ms {
            self.last_script_ms = now_ms;
            self.host.tick(now_ms);
            self.sync_scripts();
        }
    }

    fn time_us(&self) -> u64 {
        self.time_us_total()
    }

    fn deliver(&mut self, header: MavHeader, msg: MavMessage) {
        // Channel 0 is the link the message came in on: the only one the embedded vehicle has.
        if let Err(e) = self.host.mavlink_deliver(0, header, &msg) {
            self.texts.push((
                MavSeverity::MAV_SEVERITY_ERROR,
                format!("Lua mavlink receive: {e}"),
            ));
        }
    }

    fn drain(&mut self, messages: &mut Vec<MavMessage>, texts: &mut Vec<(MavSeverity, String)>) {
        messages.append(&mut self.outgoing);
        texts.append(&mut self.texts);
    }
}
