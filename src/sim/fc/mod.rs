//! The ArduCopter-faithful flight controller of the embedded vehicle: guided position control,
//! attitude control, the matrix mixer and ArduCopter's motor-loss handling, as plain
//! synchronous structs. `FlightController::step` is one 400 Hz main loop.

pub mod attitude;
pub mod filters;
pub mod mixer;
pub mod offsets;
pub mod parachute_check;
pub mod params;
pub mod pid;
pub mod position;
pub mod thrust_loss;

use nalgebra::{UnitQuaternion, Vector3};

pub use attitude::AttitudeControl;
pub use mixer::{Mixer, MixerInput, MixerLimits};
pub use params::FcParams;
pub use position::{GuidedCommand, PosControl};

use crate::model::vehicle::GRAVITY_MSS;
use crate::model::{FactorTable, Vehicle, MAX_MOTORS};
use filters::{Biquad, LowPass};
use thrust_loss::{ThrustLossCheck, ThrustLossInput};

/// What the flight controller reads each loop (its EKF's outputs and the raw IMU).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FcInput {
    pub attitude: UnitQuaternion<f64>,
    pub gyro_body_radps: Vector3<f64>,
    pub specific_force_body_mps2: Vector3<f64>,
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_mps: Vector3<f64>,
    /// Resting battery voltage for MOT_BAT_VOLT_* compensation; `None`: no compensation.
    pub battery_v: Option<f64>,
}

#[derive(Clone, Debug)]
pub struct FlightController {
    p: FcParams,
    dt_s: f64,
    pub attitude: AttitudeControl,
    pub position: PosControl,
    pub mixer: Mixer,
    thrust_loss: ThrustLossCheck,
    gyro_filter: [Biquad; 3],
    accel_filter: [Biquad; 3],
    throttle_filter: LowPass,
    throttle_hover: f64,
    command: GuidedCommand,
    yaw_target_rad: f64,
    pending: MixerInput,
    pwm_us: [f64; MAX_MOTORS],
    loops: u64,
}

impl FlightController {
    /// A controller for `vehicle` with its nominal (frame-setup) factor table.
    pub fn new(vehicle: &Vehicle, p: FcParams) -> FlightController {
        let rate = if p.loop_rate_hz.is_finite() && p.loop_rate_hz > 0.0 {
            p.loop_rate_hz
        } else {
            400.0
        };
        let dt = 1.0 / rate;
        let chain = *vehicle.output_chain();
        let hover = chain.thrust_hover;
        let mut pwm = [chain.pwm_min_us; MAX_MOTORS];
        for v in pwm.iter_mut().take(vehicle.motor_count()) {
            *v = chain.thrust_fraction_to_pwm(hover);
        }
        FlightController {
            p,
            dt_s: dt,
            attitude: AttitudeControl::new(p),
            position: PosControl::new(p),
            mixer: Mixer::new(vehicle.nominal_factors(), chain, dt),
            thrust_loss: ThrustLossCheck::default(),
            gyro_filter: [Biquad::new(rate, p.gyro_filter_hz); 3],
            accel_filter: [Biquad::new(rate, p.accel_filter_hz); 3],
            throttle_filter: LowPass::default(),
            throttle_hover: hover,
            command: GuidedCommand::default(),
            yaw_target_rad: 0.0,
            pending: MixerInput {
                throttle: hover,
                throttle_avg_max: hover,
                ..Default::default()
            },
            pwm_us: pwm,
            loops: 0,
        }
    }

    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    pub fn params(&self) -> &FcParams {
        &self.p
    }

    /// Replaces the guided set-point (SET_POSITION_TARGET_LOCAL_NED in GUIDED).
    pub fn set_guided(&mut self, cmd: GuidedCommand) {
        if let Some(y) = cmd.yaw_rad.filter(|y| y.is_finite()) {
            self.yaw_target_rad = y;
        }
        self.command = cmd;
    }

    pub fn guided(&self) -> &GuidedCommand {
        &self.command
    }

    /// `Motors_dynamic:load_factors`: false (table kept) when it does not fit this frame.
    pub fn load_factors(&mut self, table: FactorTable) -> bool {
        self.mixer.load_factors(table)
    }

    /// `poscontrol:set_posvelaccel_offset`.
    pub fn set_posvelaccel_offset(
        &mut self,
        pos: Vector3<f64>,
        vel: Vector3<f64>,
        accel: Vector3<f64>,
    ) {
        self.position.set_posvelaccel_offset(pos, vel, accel);
    }

    /// MOT_THST_HOVER as learnt in flight.
    pub fn throttle_hover(&self) -> f64 {
        self.throttle_hover
    }

    pub fn pwm_us(&self) -> &[f64] {
        &self.pwm_us[..self.mixer.motor_count()]
    }

    /// One main loop, in ArduCopter's order: rate controller and motor output on the targets of
    /// the previous loop, then the flight mode (guided position control, attitude targets).
    pub fn step(&mut self, input: &FcInput) -> &[f64] {
        let dt = self.dt_s;
        let n = self.mixer.motor_count();
        let mut gyro = Vector3::zeros();
        let mut accel = Vector3::zeros();
        for k in 0..3 {
            gyro[k] = self.gyro_filter[k].apply(input.gyro_body_radps[k]);
            accel[k] = self.accel_filter[k].apply(input.specific_force_body_mps2[k]);
        }
        if let Some(v) = input.battery_v {
            self.mixer.set_battery_voltage(v);
        }
        if !self.position.is_initialised() {
            self.position.init(
                input.position_ned_m,
                input.velocity_ned_mps,
                self.throttle_hover,
                self.throttle_hover,
            );
            let (_, _, yaw) = input.attitude.euler_angles();
            if self.command.yaw_rad.is_none() {
                self.yaw_target_rad = yaw;
            }
            self.throttle_filter.reset(self.throttle_hover);
        }

        // Rate controller and motors (fast loop).
        let limits = self.mixer.limits;
        let [r, p, y] = self.attitude.rate_controller_run(&gyro, &limits, dt);
        self.pending.roll = r;
        self.pending.pitch = p;
        self.pending.yaw = y;
        let mut pwm = [0.0; MAX_MOTORS];
        self.mixer
            .output(&self.pending, self.p.spool_time_s, &mut pwm[..n]);
        self.pwm_us[..n].copy_from_slice(&pwm[..n]);

        // Flight mode: guided.
        let (_, _, yaw_now) = input.attitude.euler_angles();
        let accel_ned = input.attitude * accel;
        let accel_up = -(accel_ned.z + GRAVITY_MSS);
        self.position.input_guided(&self.command, dt);
        let out = self.position.update(
            &input.position_ned_m,
            &input.velocity_ned_mps,
            accel_up,
            yaw_now,
            self.throttle_hover,
            self.mixer.limits.throttle_lower,
            self.mixer.limits.throttle_upper,
            dt,
        );
        self.attitude
            .set_throttle_mix_max(self.position.vel_z_control_ratio());
        self.attitude.input_euler_angle_roll_pitch_yaw(
            out.roll_rad,
            out.pitch_rad,
            self.yaw_target_rad,
            &input.attitude,
            dt,
        );
        let (thr, avg_max) = self.attitude.set_throttle_out(
            out.throttle.clamp(0.0, 1.0),
            &input.attitude,
            self.throttle_hover,
            dt,
        );
        self.pending.throttle = self
            .throttle_filter
            .apply(thr, dt, self.p.throttle_cutoff_hz)
            .clamp(0.0, 1.0);
        self.pending.throttle_avg_max = avg_max;

        // Motor-loss handling (crash_check.cpp) and hover learning (Copter::update_throttle_hover).
        let (tr, tp, _) = self.attitude.attitude_target().euler_angles();
        let fire = self.thrust_loss.update(
            &ThrustLossInput {
                boost_active: self.mixer.thrust_boost(),
                target_roll_rad: tr,
                target_pitch_rad: tp,
                throttle_in: self.attitude.throttle_in(),
                throttle_upper_limit: self.mixer.limits.throttle_upper,
                climb_rate_mps: -input.velocity_ned_mps.z,
                att_error_rad: self.attitude.att_error_angle_rad(),
            },
            1.0 / dt,
        );
        if fire {
            self.mixer.set_thrust_boost(true);
        }
        if self.p.hover_learn {
            let (roll, pitch, _) = input.attitude.euler_angles();
            let five = 5.0_f64.to_radians();
            let level =
                roll.abs() < five && pitch.abs() < five && input.velocity_ned_mps.z.abs() < 0.6;
            if self.command.velocity_ned_mps.is_none_or(|v| v.z == 0.0) && level {
                let t = self.pending.throttle;
                self.throttle_hover += dt / (dt + 10.0) * (t - self.throttle_hover);
                self.throttle_hover = self.throttle_hover.clamp(0.125, 0.6875);
            }
        }
        self.loops += 1;
        &self.pwm_us[..n]
    }
}
