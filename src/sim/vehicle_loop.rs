//! `SimVehicle`: the embedded default vehicle, physics and flight controller in closed loop.
//! The MAVLink endpoint (`nfft sim`), the bridge's tests and the demo all drive this one type.

use nalgebra::{UnitQuaternion, Vector3};

use super::failure::{FailureEvent, FailureKind};
use super::fc::{FcInput, FcParams, FlightController, GuidedCommand};
use super::physics::{Sim, SimConfig, SimTruth};
use super::rigid_body::BodyState;
use super::trajectory::Trajectory;
use crate::model::{FactorTable, Vehicle, MAX_MOTORS};

#[derive(Clone, Debug)]
pub struct SimVehicleConfig {
    pub sim: SimConfig,
    /// Flight-controller parameters; `None` gives `FcParams::for_vehicle`.
    pub fc: Option<FcParams>,
    /// Where the vehicle starts, flying level at hover, NED.
    pub start_position_ned_m: Vector3<f64>,
    pub start_yaw_rad: f64,
    /// Battery voltage the flight controller compensates for (MOT_BAT_VOLT_*); `None`: none.
    pub battery_v: Option<f64>,
    /// Start disarmed (motors stopped) when the start position is on the ground. Off by default:
    /// the vehicle then flies under the guided controller from the first step wherever it starts.
    pub start_disarmed: bool,
}

impl Default for SimVehicleConfig {
    fn default() -> Self {
        SimVehicleConfig {
            sim: SimConfig::default(),
            fc: None,
            start_position_ned_m: Vector3::new(0.0, 0.0, -10.0),
            start_yaw_rad: 0.0,
            battery_v: None,
            start_disarmed: false,
        }
    }
}

/// Telemetry-like outputs: what the flight controller would report over MAVLink.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Telemetry {
    pub time_us: u64,
    pub specific_force_body_mps2: Vector3<f64>,
    pub gyro_body_radps: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    pub velocity_ned_mps: Vector3<f64>,
    pub position_ned_m: Vector3<f64>,
    /// SERVOn PWM, index i = motor i+1; entries past `motor_count` are 0.
    pub pwm_us: [f64; MAX_MOTORS],
    pub rpm: Option<[f64; MAX_MOTORS]>,
    pub motor_count: usize,
}

/// Where the vehicle is in its flight, as ArduCopter's arming and spool states see it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlightPhase {
    /// Motors at MOT_PWM_MIN (spool state SHUT_DOWN).
    Disarmed,
    /// Armed on the ground, motors at MOT_SPIN_ARM (GROUND_IDLE).
    Armed,
    /// Flying under the guided controller (THROTTLE_UNLIMITED).
    Flying,
    /// Descending at LAND_SPEED; disarms 1 s after touching down.
    Landing,
}

/// What the vehicle refuses, in the words ArduPilot would use.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("Arm: vehicle is already armed")]
    AlreadyArmed,
    #[error("Disarm: vehicle is flying (expected to be on the ground)")]
    Flying,
    #[error("Takeoff: vehicle is not armed")]
    NotArmed,
    #[error("Takeoff: expected an altitude between 0.5 and 1000 m, got {0}")]
    BadAltitude(f64),
}

/// ArduCopter's LAND_SPEED default, m/s.
const LAND_SPEED_MPS: f64 = 0.5;

#[derive(Clone, Debug)]
pub struct SimVehicle {
    vehicle: Vehicle,
    sim: Sim,
    fc: FlightController,
    fc_every: u64,
    steps: u64,
    battery_v: Option<f64>,
    trajectory: Option<(Trajectory, f64)>,
    fc_params: FcParams,
    phase: FlightPhase,
    ground_since_s: Option<f64>,
    ground_z_ned_m: Option<f64>,
    /// Forced outputs, as `SRV_Channels:set_output_pwm_chan_timeout` sets them; NaN = none.
    pwm_override_us: [f64; MAX_MOTORS],
}

impl SimVehicle {
    /// A vehicle at the start position, flying level at hover and holding it in GUIDED; or, with
    /// `start_disarmed` and a start on the ground, disarmed there.
    pub fn new(vehicle: Vehicle, cfg: SimVehicleConfig) -> SimVehicle {
        let initial = BodyState::at_rest(cfg.start_position_ned_m, cfg.start_yaw_rad);
        let ground_z_ned_m = cfg.sim.ground_z_ned_m;
        let grounded =
            cfg.start_disarmed && ground_z_ned_m.is_some_and(|g| cfg.start_position_ned_m.z >= g);
        let sim = Sim::new(&vehicle, cfg.sim, initial);
        let p = cfg.fc.unwrap_or_else(|| FcParams::for_vehicle(&vehicle));
        let mut fc = FlightController::new(&vehicle, p);
        let ratio = (1.0 / sim.dt_s() / (1.0 / fc.dt_s())).round().max(1.0) as u64;
        fc.set_guided(GuidedCommand {
            position_ned_m: Some(cfg.start_position_ned_m),
            yaw_rad: Some(cfg.start_yaw_rad),
            ..Default::default()
        });
        SimVehicle {
            vehicle,
            sim,
            fc,
            fc_every: ratio,
            steps: 0,
            battery_v: cfg.battery_v,
            trajectory: None,
            fc_params: p,
            phase: if grounded {
                FlightPhase::Disarmed
            } else {
                FlightPhase::Flying
            },
            ground_since_s: None,
            ground_z_ned_m,
            pwm_override_us: [f64::NAN; MAX_MOTORS],
        }
    }

    pub fn phase(&self) -> FlightPhase {
        self.phase
    }

    pub fn armed(&self) -> bool {
        self.phase != FlightPhase::Disarmed
    }

    pub fn on_ground(&self) -> bool {
        self.sim.on_ground()
    }

    /// Arms on the ground (motors to MOT_SPIN_ARM).
    pub fn arm(&mut self) -> Result<(), SimError> {
        if self.phase != FlightPhase::Disarmed {
            return Err(SimError::AlreadyArmed);
        }
        self.phase = FlightPhase::Armed;
        Ok(())
    }

    /// Disarms; refused while flying.
    pub fn disarm(&mut self) -> Result<(), SimError> {
        if matches!(self.phase, FlightPhase::Flying | FlightPhase::Landing) && !self.sim.on_ground()
        {
            return Err(SimError::Flying);
        }
        self.phase = FlightPhase::Disarmed;
        Ok(())
    }

    /// GUIDED take-off to `altitude_m` above the ground (MAV_CMD_NAV_TAKEOFF): the guided
    /// controller starts afresh (as ArduCopter initialises it at take-off) and climbs at
    /// WPNAV_SPEED_UP to a point above where the vehicle stands.
    pub fn takeoff(&mut self, altitude_m: f64) -> Result<(), SimError> {
        if !(altitude_m.is_finite() && (0.5..=1000.0).contains(&altitude_m)) {
            return Err(SimError::BadAltitude(altitude_m));
        }
        if self.phase == FlightPhase::Disarmed {
            return Err(SimError::NotArmed);
        }
        let here = self.sim.state().position_ned_m;
        let ground = self.ground_z_ned_m.unwrap_or(here.z);
        let (_, _, yaw) = self.sim.state().attitude.euler_angles();
        if self.phase == FlightPhase::Armed {
            let table = *self.fc.mixer.factors();
            self.fc = FlightController::new(&self.vehicle, self.fc_params);
            self.fc.load_factors(table);
        }
        self.phase = FlightPhase::Flying;
        self.set_guided(GuidedCommand {
            position_ned_m: Some(Vector3::new(here.x, here.y, ground - altitude_m)),
            yaw_rad: Some(yaw),
            ..Default::default()
        });
        Ok(())
    }

    /// LAND: descend at LAND_SPEED holding yaw; disarm 1 s after touch-down.
    pub fn land(&mut self) {
        if matches!(self.phase, FlightPhase::Flying | FlightPhase::Landing) {
            let (_, _, yaw) = self.sim.state().attitude.euler_angles();
            self.set_guided(GuidedCommand {
                velocity_ned_mps: Some(Vector3::new(0.0, 0.0, LAND_SPEED_MPS)),
                yaw_rad: Some(yaw),
                ..Default::default()
            });
            self.phase = FlightPhase::Landing;
        }
    }

    /// SITL's SIM_ENGINE_FAIL (servo bitmask, bit 0 = SERVO1) and SIM_ENGINE_MUL, from now on:
    /// earlier SITL-style failures end, and each motor in `mask` gets the multiplier.
    pub fn set_sitl_engine_failure(&mut self, mask: u32, multiplier: f64) {
        let t = self.sim.time_s();
        self.sim
            .failures_mut()
            .end_active(t, |k| matches!(k, FailureKind::PwmMultiplier { .. }));
        if !multiplier.is_finite() || mask == 0 {
            return;
        }
        for i in 0..self.vehicle.motor_count().min(32) {
            if mask & (1 << i) != 0 {
                self.sim.failures_mut().push(FailureEvent {
                    motor: i as u8 + 1,
                    start_s: t,
                    end_s: None,
                    kind: FailureKind::PwmMultiplier {
                        multiplier: multiplier.clamp(0.0, 1.0),
                    },
                });
            }
        }
    }

    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    pub fn fc(&self) -> &FlightController {
        &self.fc
    }

    pub fn fc_mut(&mut self) -> &mut FlightController {
        &mut self.fc
    }

    pub fn time_s(&self) -> f64 {
        self.sim.time_s()
    }

    pub fn time_us(&self) -> u64 {
        self.sim.time_us()
    }

    /// Physics step, s.
    pub fn dt_s(&self) -> f64 {
        self.sim.dt_s()
    }

    /// One physics step; the flight controller runs on every `fc_every`-th while flying.
    /// Disarmed motors get MOT_PWM_MIN, armed ones on the ground MOT_SPIN_ARM.
    pub fn step(&mut self) {
        let n = self.vehicle.motor_count();
        let mut buf = [0.0; MAX_MOTORS];
        match self.phase {
            FlightPhase::Disarmed => buf[..n].fill(self.vehicle.output_chain().pwm_min_us),
            FlightPhase::Armed => buf[..n].fill(self.vehicle.output_chain().arm_pwm()),
            FlightPhase::Flying | FlightPhase::Landing => {
                if self.steps.is_multiple_of(self.fc_every) {
                    if let Some((tr, t0)) = self.trajectory {
                        self.fc.set_guided(tr.command(self.sim.time_s() - t0));
                    }
                    let s = self.sim.sensors();
                    let truth = self.sim.truth();
                    let input = FcInput {
                        attitude: truth.state.attitude,
                        gyro_body_radps: s.gyro_body_radps,
                        specific_force_body_mps2: s.specific_force_body_mps2,
                        position_ned_m: truth.state.position_ned_m,
                        velocity_ned_mps: truth.state.velocity_ned_mps,
                        battery_v: self.battery_v,
                    };
                    self.fc.step(&input);
                }
                let pwm = self.fc.pwm_us();
                buf[..pwm.len()].copy_from_slice(pwm);
            }
        }
        self.apply_overrides(&mut buf);
        self.sim.step(&buf[..n]);
        self.steps += 1;
        // ArduCopter's land detector, reduced to its outcome: 1 s on the ground while landing.
        if self.phase == FlightPhase::Landing && self.sim.on_ground() {
            let t = self.sim.time_s();
            let since = *self.ground_since_s.get_or_insert(t);
            if t - since >= 1.0 {
                self.phase = FlightPhase::Disarmed;
                self.ground_since_s = None;
            }
        } else {
            self.ground_since_s = None;
        }
    }

    /// Steps until `seconds` more of simulated time have passed.
    pub fn run_for(&mut self, seconds: f64) {
        let n = (seconds / self.sim.dt_s()).round().max(0.0) as u64;
        for _ in 0..n {
            self.step();
        }
    }

    pub fn telemetry(&self) -> Telemetry {
        let s = self.sim.sensors();
        let st = self.sim.state();
        let mut pwm_us = [0.0; MAX_MOTORS];
        let n = self.vehicle.motor_count();
        match self.phase {
            FlightPhase::Disarmed => pwm_us[..n].fill(self.vehicle.output_chain().pwm_min_us),
            FlightPhase::Armed => pwm_us[..n].fill(self.vehicle.output_chain().arm_pwm()),
            _ => pwm_us[..n].copy_from_slice(self.fc.pwm_us()),
        }
        self.apply_overrides(&mut pwm_us);
        Telemetry {
            time_us: s.time_us,
            specific_force_body_mps2: s.specific_force_body_mps2,
            gyro_body_radps: s.gyro_body_radps,
            attitude: st.attitude,
            velocity_ned_mps: st.velocity_ned_mps,
            position_ned_m: st.position_ned_m,
            pwm_us,
            rpm: s.rpm,
            motor_count: self.vehicle.motor_count(),
        }
    }

    /// Ground truth: η, rotor thrusts, the residual aerodynamic force, wind, the true state.
    pub fn truth(&self) -> &SimTruth {
        self.sim.truth()
    }

    /// `Motors_dynamic:load_factors`; false when the table does not fit (old one kept).
    pub fn set_factor_table(&mut self, table: FactorTable) -> bool {
        self.fc.load_factors(table)
    }

    /// `poscontrol:set_posvelaccel_offset`: a new offset target (sim/fc/offsets.rs).
    pub fn set_posvelaccel_offset(
        &mut self,
        pos: Vector3<f64>,
        vel: Vector3<f64>,
        accel: Vector3<f64>,
    ) {
        self.fc.set_posvelaccel_offset(pos, vel, accel);
    }

    /// Adds a failure to the script (times are simulated seconds).
    pub fn inject_failure(&mut self, e: FailureEvent) {
        self.sim.failures_mut().push(e);
    }

    /// A guided set-point; cancels any trajectory.
    pub fn set_guided(&mut self, cmd: GuidedCommand) {
        self.trajectory = None;
        self.fc.set_guided(cmd);
    }

    /// Follows `tr` from now on.
    pub fn set_trajectory(&mut self, tr: Trajectory) {
        self.trajectory = Some((tr, self.sim.time_s()));
    }

    /// Forces motor `index`'s output (0-based) to `pwm_us`, or releases it with `None`. The
    /// override replaces what the mixer commands, both at the motor and in SERVO_OUTPUT_RAW,
    /// as ArduPilot's servo override does.
    pub fn set_pwm_override(&mut self, index: usize, pwm_us: Option<f64>) {
        if let Some(slot) = self.pwm_override_us.get_mut(index) {
            *slot = pwm_us.filter(|p| p.is_finite()).unwrap_or(f64::NAN);
        }
    }

    fn apply_overrides(&self, pwm: &mut [f64; MAX_MOTORS]) {
        for (p, o) in pwm.iter_mut().zip(self.pwm_override_us) {
            if o.is_finite() {
                *p = o;
            }
        }
    }

    /// Every motor stopped at once, as AP_Parachute's release disarms them.
    pub fn stop_motors(&mut self) {
        let t = self.sim.time_s();
        for motor in 1..=self.vehicle.motor_count() {
            self.sim
                .failures_mut()
                .push(super::failure::FailureEvent::complete(motor as u8, t, None));
        }
    }

    /// The canopy open: its drag (`drag_area_m2`, Cd·A) joins the body's.
    pub fn open_canopy(&mut self, drag_area_m2: f64) {
        self.sim.deploy_parachute(drag_area_m2);
    }

    /// The failure script, to end or add events while flying (SIM_ENGINE_* changes).
    pub fn failures_mut(&mut self) -> &mut super::failure::FailureScript {
        self.sim.failures_mut()
    }
}
