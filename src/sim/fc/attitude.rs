//! AC_AttitudeControl as ArduCopter runs it in guided flight: input shaping of the lean-angle
//! and heading targets (ATC_INPUT_TC, ATC_ACCEL_*_MAX), the angle controller (square-root
//! controller on the quaternion error, ATC_ANG_*_P) with the shaped rate as feed-forward, and the
//! rate PIDs (ATC_RAT_*). Behaviour from libraries/AC_AttitudeControl/AC_AttitudeControl.cpp and
//! AC_AttitudeControl_Multi.cpp; the thrust-vector/heading split of
//! `thrust_heading_rotation_angles` is approximated by the body-frame rotation vector of the
//! error, which agrees to second order in the error.

use nalgebra::{UnitQuaternion, Vector3};

use super::mixer::MixerLimits;
use super::params::FcParams;
use super::pid::{sqrt_controller, Pid};

const DEG: f64 = std::f64::consts::PI / 180.0;

fn wrap_pi(a: f64) -> f64 {
    let mut x = (a + std::f64::consts::PI) % (2.0 * std::f64::consts::PI);
    if x < 0.0 {
        x += 2.0 * std::f64::consts::PI;
    }
    x - std::f64::consts::PI
}

/// `input_shaping_angle`: the rate that brings `error` to zero with limited deceleration,
/// reached from `target_rate` with limited acceleration.
fn input_shaping_angle(
    error: f64,
    input_tc: f64,
    accel_max: f64,
    target_rate: f64,
    dt: f64,
) -> f64 {
    let desired = sqrt_controller(error, 1.0 / input_tc.max(0.01), accel_max, dt);
    if accel_max > 0.0 {
        let d = accel_max * dt;
        desired.clamp(target_rate - d, target_rate + d)
    } else {
        desired
    }
}

/// Euler-angle rates → body angular velocity at attitude (roll, pitch).
fn euler_rate_to_ang_vel(roll: f64, pitch: f64, rate: Vector3<f64>) -> Vector3<f64> {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    Vector3::new(
        rate.x - sp * rate.z,
        cr * rate.y + sr * cp * rate.z,
        -sr * rate.y + cp * cr * rate.z,
    )
}

#[derive(Clone, Debug)]
pub struct AttitudeControl {
    p: FcParams,
    attitude_target: UnitQuaternion<f64>,
    euler_rate_target: Vector3<f64>,
    /// Feed-forward angular velocity of the target, in the target frame.
    ang_vel_target: Vector3<f64>,
    /// Rate demand passed to the rate controller, body frame.
    rate_target_body: Vector3<f64>,
    pids: [Pid; 3],
    att_error_angle_rad: f64,
    throttle_in: f64,
    throttle_rpy_mix: f64,
    throttle_rpy_mix_desired: f64,
    primed: bool,
}

impl AttitudeControl {
    pub fn new(p: FcParams) -> AttitudeControl {
        AttitudeControl {
            p,
            attitude_target: UnitQuaternion::identity(),
            euler_rate_target: Vector3::zeros(),
            ang_vel_target: Vector3::zeros(),
            rate_target_body: Vector3::zeros(),
            pids: [
                Pid::new(p.rate_roll),
                Pid::new(p.rate_pitch),
                Pid::new(p.rate_yaw),
            ],
            att_error_angle_rad: 0.0,
            throttle_in: 0.0,
            throttle_rpy_mix: p.thr_mix_max,
            throttle_rpy_mix_desired: p.thr_mix_max,
            primed: false,
        }
    }

    /// `input_euler_angle_roll_pitch_yaw` with ATC_RATE_FF_ENAB: shapes the targets, advances
    /// the target attitude and runs the angle controller against `body`.
    pub fn input_euler_angle_roll_pitch_yaw(
        &mut self,
        roll: f64,
        pitch: f64,
        yaw: f64,
        body: &UnitQuaternion<f64>,
        dt: f64,
    ) {
        if !self.primed {
            self.attitude_target = *body;
            self.primed = true;
        }
        let (r, p, y) = self.attitude_target.euler_angles();
        let [ar, ap, ay] = self.p.accel_max_radss;
        let tc = self.p.input_tc_s;
        self.euler_rate_target.x =
            input_shaping_angle(wrap_pi(roll - r), tc, ar, self.euler_rate_target.x, dt);
        self.euler_rate_target.y =
            input_shaping_angle(wrap_pi(pitch - p), tc, ap, self.euler_rate_target.y, dt);
        let yr = input_shaping_angle(wrap_pi(yaw - y), tc, ay, self.euler_rate_target.z, dt);
        self.euler_rate_target.z = yr.clamp(-self.p.slew_yaw_radps, self.p.slew_yaw_radps);
        self.ang_vel_target = euler_rate_to_ang_vel(r, p, self.euler_rate_target);
        self.attitude_target = UnitQuaternion::from_euler_angles(
            r + self.euler_rate_target.x * dt,
            p + self.euler_rate_target.y * dt,
            y + self.euler_rate_target.z * dt,
        );
        self.run_quat(body, dt);
    }

    /// `attitude_controller_run_quat`: angle error → body rate demand plus feed-forward.
    fn run_quat(&mut self, body: &UnitQuaternion<f64>, dt: f64) {
        let to_body = body.inverse() * self.attitude_target;
        let err = to_body.scaled_axis();
        self.att_error_angle_rad = err.norm();
        let [ar, ap, ay] = self.p.accel_max_radss;
        let lim_rp = |a: f64| (a / 2.0).clamp(40.0 * DEG, 720.0 * DEG);
        let lim_y = (ay / 2.0).clamp(10.0 * DEG, 120.0 * DEG);
        let mut rate = Vector3::new(
            sqrt_controller(err.x, self.p.angle_p[0], lim_rp(ar), dt),
            sqrt_controller(err.y, self.p.angle_p[1], lim_rp(ap), dt),
            sqrt_controller(err.z, self.p.angle_p[2], lim_y, dt),
        );
        rate += to_body * self.ang_vel_target;
        self.rate_target_body = rate;
    }

    /// `rate_controller_run`: the rate PIDs on filtered gyro, integrators held where the mixer
    /// saturated. Returns roll, pitch, yaw demands for the mixer (±1 nominal).
    pub fn rate_controller_run(
        &mut self,
        gyro_body_radps: &Vector3<f64>,
        limits: &MixerLimits,
        dt: f64,
    ) -> [f64; 3] {
        let lim = [limits.roll, limits.pitch, limits.yaw];
        let mut out = [0.0; 3];
        for k in 0..3 {
            out[k] =
                self.pids[k].update_all(self.rate_target_body[k], gyro_body_radps[k], dt, lim[k]);
        }
        out
    }

    /// `set_throttle_out` with angle boost; returns the throttle the motors get (before their
    /// filter) and the `throttle_avg_max` for the mixer.
    pub fn set_throttle_out(
        &mut self,
        throttle_in: f64,
        body: &UnitQuaternion<f64>,
        throttle_hover: f64,
        dt: f64,
    ) -> (f64, f64) {
        self.throttle_in = throttle_in;
        // update_throttle_rpy_mix: slew towards the desired mix.
        let d = self.throttle_rpy_mix_desired - self.throttle_rpy_mix;
        self.throttle_rpy_mix += if d > 0.0 {
            d.min(2.0 * dt)
        } else {
            d.max(-0.5 * dt)
        };
        let out = if self.p.angle_boost {
            let (r, p, _) = body.euler_angles();
            let cos_tilt = r.cos() * p.cos();
            let inverted = (10.0 * cos_tilt).clamp(0.0, 1.0);
            inverted * throttle_in / cos_tilt.clamp(0.1, 1.0)
        } else {
            throttle_in
        };
        let mix = self.throttle_rpy_mix;
        let avg_max = throttle_in.max(throttle_in * (1.0 - mix).max(0.0) + throttle_hover * mix);
        (out, avg_max)
    }

    /// `set_throttle_mix_max(ratio)`: the guided position controller's vertical health ratio.
    pub fn set_throttle_mix_max(&mut self, ratio: f64) {
        let r = ratio.clamp(0.0, 1.0);
        self.throttle_rpy_mix_desired =
            self.p.thr_mix_min + (self.p.thr_mix_max - self.p.thr_mix_min) * r;
    }

    pub fn throttle_in(&self) -> f64 {
        self.throttle_in
    }

    /// Angle between target and measured attitude (`get_att_error_angle_deg`, in radians).
    pub fn att_error_angle_rad(&self) -> f64 {
        self.att_error_angle_rad
    }

    pub fn attitude_target(&self) -> &UnitQuaternion<f64> {
        &self.attitude_target
    }

    pub fn rate_target_body(&self) -> &Vector3<f64> {
        &self.rate_target_body
    }
}
