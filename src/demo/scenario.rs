//! The paper's experiment as a scripted flight of the embedded vehicle (§IV-B): take off to
//! 10 m, fly a rectangle at 7.5 m/s ground speed, fail the rear-left outboard motor for 5 s
//! during the first long leg, then let it recover and finish the lap.
//!
//! The script drives the vehicle through the same calls a ground station's commands reach
//! (arm, take-off, guided targets, SIM_ENGINE_* parameters), inside the simulation's own
//! step, so every flight of a seed is flown the same way whatever the bridge does. It records
//! the ground truth the bridge never sees: attitude and its target, position and its target,
//! true η and the true residual aerodynamic force.

use nalgebra::{UnitQuaternion, Vector3};

use crate::sim::trajectory::rounded_rectangle_perimeter;
use crate::sim::{SimVehicle, Trajectory};
use crate::sitl::embedded::EmbeddedVehicle;
use crate::sitl::runner::SimulatedAutopilot;
use crate::sitl::{Autopilot, CopterMode};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScenarioConfig {
    /// ArduPilot motor number that fails.
    pub failed_motor: usize,
    /// SIM_ENGINE_MUL during the failure: 0 is a dead motor.
    pub failure_multiplier: f32,
    pub altitude_m: f64,
    pub speed_mps: f64,
    pub north_m: f64,
    pub east_m: f64,
    /// Corners are flown as arcs of this radius at constant speed (a sharp corner at 7.5 m/s
    /// is no trajectory a multirotor can follow; its lag would swamp the failure's effect).
    pub corner_radius_m: f64,
    /// The speed ramps up from hover over this long at the start of the lap.
    pub ramp_s: f64,
    /// Failure onset, seconds after the rectangle starts.
    pub failure_at_s: f64,
    pub failure_duration_s: f64,
    /// Recording rate of the truth, Hz.
    pub record_hz: f64,
    /// Fit the parachute (CHUTE_ENABLED 1) before take-off.
    pub parachute: bool,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        ScenarioConfig {
            failed_motor: 6,
            failure_multiplier: 0.0,
            altitude_m: 10.0,
            speed_mps: 7.5,
            north_m: 90.0,
            east_m: 30.0,
            corner_radius_m: 15.0,
            ramp_s: 3.0,
            failure_at_s: 4.0,
            failure_duration_s: 5.0,
            record_hz: 50.0,
            parachute: false,
        }
    }
}

impl ScenarioConfig {
    /// A vehicle that cannot fly on after losing a motor (a quad-X): the same lap 30 m up
    /// with a parachute fitted, so that a release above CHUTE_ALT_MIN (10 m) has room to open,
    /// and the front-right motor lost for good.
    pub fn parachute_lap() -> ScenarioConfig {
        ScenarioConfig {
            failed_motor: 1,
            altitude_m: 30.0,
            // Longer than the flight: the failure stays.
            failure_duration_s: 60.0,
            parachute: true,
            ..ScenarioConfig::default()
        }
    }

    /// From take-off to the lap's start: the climb at ArduCopter's 2.5 m/s (WPNAV_SPEED_UP)
    /// and time to settle, s of vehicle time.
    pub fn climb_s(&self) -> f64 {
        8.0 + self.altitude_m / 2.5
    }

    /// The whole flight: the pad, the climb, the lap and a second after it.
    pub fn flight_s(&self) -> f64 {
        1.0 + self.climb_s() + self.lap_s() + 1.0
    }

    pub fn lap_s(&self) -> f64 {
        self.ramp_s
            + rounded_rectangle_perimeter(self.north_m, self.east_m, self.corner_radius_m)
                / self.speed_mps
    }

    /// The lap as a guided trajectory, starting at the hover point `altitude_m` up.
    pub fn trajectory(&self) -> Trajectory {
        Trajectory::RoundedRectangle {
            origin_ned_m: Vector3::new(0.0, 0.0, -self.altitude_m),
            north_m: self.north_m,
            east_m: self.east_m,
            speed_mps: self.speed_mps,
            corner_radius_m: self.corner_radius_m,
            ramp_s: self.ramp_s,
            yaw_rad: 0.0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    Ground,
    Climb,
    Rectangle,
    Done,
}

/// One row of ground truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthRow {
    pub time_us: u64,
    pub phase_rectangle: bool,
    pub failure_active: bool,
    pub attitude: UnitQuaternion<f64>,
    pub attitude_target: UnitQuaternion<f64>,
    pub position_ned_m: Vector3<f64>,
    pub position_target_ned_m: Vector3<f64>,
    pub eta: [f64; crate::model::MAX_MOTORS],
    pub aero_force_ned_n: Vector3<f64>,
}

impl TruthRow {
    /// The simulator's truth at its present time, with the script's flags and target.
    pub fn of(
        sim: &SimVehicle,
        phase_rectangle: bool,
        failure_active: bool,
        position_target_ned_m: Vector3<f64>,
    ) -> TruthRow {
        let truth = sim.truth();
        TruthRow {
            time_us: sim.time_us(),
            phase_rectangle,
            failure_active,
            attitude: truth.state.attitude,
            attitude_target: *sim.fc().attitude.attitude_target(),
            position_ned_m: truth.state.position_ned_m,
            position_target_ned_m,
            eta: truth.eta,
            aero_force_ned_n: truth.aero_force_ned_n,
        }
    }
}

pub struct Scenario {
    pub vehicle: EmbeddedVehicle,
    cfg: ScenarioConfig,
    trajectory: Trajectory,
    phase: Phase,
    rect_start_us: Option<u64>,
    failure_on: bool,
    failure_done: bool,
    pub onset_us: Option<u64>,
    pub cleared_us: Option<u64>,
    /// The parachute's release and the ground contact after the onset, vehicle µs, with the
    /// speed at contact.
    pub released_us: Option<u64>,
    pub landed: Option<(u64, f64)>,
    last_speed_mps: f64,
    next_record_us: u64,
    pub truth: Vec<TruthRow>,
}

impl Scenario {
    pub fn new(vehicle: EmbeddedVehicle, cfg: ScenarioConfig) -> Scenario {
        let trajectory = cfg.trajectory();
        Scenario {
            vehicle,
            cfg,
            trajectory,
            phase: Phase::Ground,
            rect_start_us: None,
            failure_on: false,
            failure_done: false,
            onset_us: None,
            cleared_us: None,
            released_us: None,
            landed: None,
            last_speed_mps: 0.0,
            next_record_us: 0,
            truth: Vec::new(),
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn config(&self) -> &ScenarioConfig {
        &self.cfg
    }

    fn t_s(&self) -> f64 {
        self.vehicle.time_us() as f64 * 1e-6
    }

    fn advance_script(&mut self) {
        let now = self.vehicle.time_us();
        match self.phase {
            // Give the scripts a second to set up the mixer, as a vehicle on the pad would.
            Phase::Ground if self.t_s() >= 1.0 => {
                if self.cfg.parachute {
                    self.vehicle.param_set("CHUTE_ENABLED", 1.0);
                }
                let ok =
                    self.vehicle.set_mode(CopterMode::Guided).is_ok() && self.vehicle.arm().is_ok();
                if ok && self.vehicle.takeoff(self.cfg.altitude_m).is_ok() {
                    self.phase = Phase::Climb;
                }
            }
            Phase::Climb => {
                let alt = -self.vehicle.snapshot().position_ned_m.z;
                if (alt - self.cfg.altitude_m).abs() < 0.3 && self.t_s() >= self.cfg.climb_s() {
                    self.vehicle.fly_trajectory(self.trajectory);
                    self.rect_start_us = Some(now);
                    self.phase = Phase::Rectangle;
                }
            }
            Phase::Rectangle => {
                let t = (now - self.rect_start_us.unwrap_or(now)) as f64 * 1e-6;
                if !self.failure_on && !self.failure_done && t >= self.cfg.failure_at_s {
                    let mask = 1u32 << (self.cfg.failed_motor - 1);
                    self.vehicle
                        .param_set("SIM_ENGINE_MUL", self.cfg.failure_multiplier);
                    self.vehicle.param_set("SIM_ENGINE_FAIL", mask as f32);
                    self.failure_on = true;
                    self.onset_us = Some(now);
                }
                if self.failure_on && t >= self.cfg.failure_at_s + self.cfg.failure_duration_s {
                    self.vehicle.param_set("SIM_ENGINE_FAIL", 0.0);
                    self.failure_on = false;
                    self.failure_done = true;
                    self.cleared_us = Some(now);
                }
                if t >= self.cfg.lap_s() {
                    self.phase = Phase::Done;
                }
            }
            _ => {}
        }
    }

    /// The release and the ground contact, once the failure has begun.
    fn watch_fall(&mut self) {
        if self.onset_us.is_none() {
            return;
        }
        let now = self.vehicle.time_us();
        if self.released_us.is_none() && self.vehicle.parachute_released() {
            self.released_us = Some(now);
        }
        let sim = self.vehicle.sim().sim();
        if self.landed.is_none() {
            if sim.on_ground() {
                self.landed = Some((now, self.last_speed_mps));
            } else {
                self.last_speed_mps = sim.truth().state.velocity_ned_mps.norm();
            }
        }
    }

    fn record(&mut self) {
        let now = self.vehicle.time_us();
        if now < self.next_record_us || !self.vehicle.in_air() {
            return;
        }
        self.next_record_us = now + (1e6 / self.cfg.record_hz) as u64;
        let sim = self.vehicle.sim();
        let truth = sim.truth();
        let rect_t = self.rect_start_us.map(|t0| (now - t0) as f64 * 1e-6);
        let target = match rect_t {
            Some(t) => self
                .trajectory
                .command(t)
                .position_ned_m
                .unwrap_or(truth.state.position_ned_m),
            None => sim.fc().position.pos_target(),
        };
        let mut row = TruthRow::of(sim, self.phase == Phase::Rectangle, self.failure_on, target);
        // On the vehicle's clock, as the onset and the bridge's events are (the embedded
        // vehicle's clock runs ahead of its simulator's by the boot time).
        row.time_us = now;
        self.truth.push(row);
    }
}

impl Autopilot for Scenario {
    fn arm(&mut self) -> Result<(), String> {
        self.vehicle.arm()
    }
    fn disarm(&mut self) -> Result<(), String> {
        self.vehicle.disarm()
    }
    fn release_parachute(&mut self) -> Result<(), String> {
        self.vehicle.release_parachute()
    }
    fn armed(&self) -> bool {
        self.vehicle.armed()
    }
    fn set_mode(&mut self, mode: CopterMode) -> Result<(), String> {
        self.vehicle.set_mode(mode)
    }
    fn mode(&self) -> CopterMode {
        self.vehicle.mode()
    }
    fn takeoff(&mut self, altitude_m: f64) -> Result<(), String> {
        self.vehicle.takeoff(altitude_m)
    }
    fn guided_target(&mut self, target: crate::sitl::GuidedTarget) -> Result<(), String> {
        self.vehicle.guided_target(target)
    }
    fn snapshot(&self) -> crate::sitl::VehicleSnapshot {
        self.vehicle.snapshot()
    }
    fn param_count(&self) -> usize {
        self.vehicle.param_count()
    }
    fn param_at(&self, index: usize) -> Option<(String, f32)> {
        self.vehicle.param_at(index)
    }
    fn param_index(&self, name: &str) -> Option<usize> {
        self.vehicle.param_index(name)
    }
    fn param_set(&mut self, name: &str, value: f32) -> bool {
        self.vehicle.param_set(name, value)
    }
}

impl SimulatedAutopilot for Scenario {
    fn dt_s(&self) -> f64 {
        self.vehicle.dt_s()
    }
    fn step(&mut self) {
        self.advance_script();
        self.vehicle.step();
        self.watch_fall();
        self.record();
    }
    fn time_us(&self) -> u64 {
        self.vehicle.time_us()
    }
    fn deliver(
        &mut self,
        header: mavlink::MavHeader,
        msg: mavlink::dialects::ardupilotmega::MavMessage,
    ) {
        self.vehicle.deliver(header, msg)
    }
    fn drain(
        &mut self,
        messages: &mut Vec<mavlink::dialects::ardupilotmega::MavMessage>,
        texts: &mut Vec<(mavlink::dialects::ardupilotmega::MavSeverity, String)>,
    ) {
        self.vehicle.drain(messages, texts)
    }
}
