//! AC_PosControl as guided mode drives it (libraries/AC_AttitudeControl/AC_PosControl.cpp):
//! kinematic shaping of the guided set-point, position P (square-root controller) → velocity PID
//! → acceleration (+ feed-forward + offsets) → lean angles; vertically position P → velocity P →
//! acceleration PID → throttle about the hover throttle. `set_posvelaccel_offset` sets an offset
//! target that the applied offsets follow through AC_PosControl's own shaper (offsets.rs), and
//! those are added to the shaped targets. SI units throughout; the PSC_ACCZ
//! gains are converted (see params.rs).

use nalgebra::{Vector2, Vector3};

use super::filters::lowpass_alpha;
use super::offsets::{OffsetLimits, OffsetPath};
use super::params::FcParams;
use super::pid::{sqrt_controller, Pid, PidGains};
use crate::model::vehicle::GRAVITY_MSS;

/// A guided-mode set-point (SET_POSITION_TARGET_LOCAL_NED's fields), NED.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GuidedCommand {
    pub position_ned_m: Option<Vector3<f64>>,
    pub velocity_ned_mps: Option<Vector3<f64>>,
    pub accel_ned_mps2: Option<Vector3<f64>>,
    pub yaw_rad: Option<f64>,
}

/// AC_PID_2D: the horizontal velocity PID, with its integrator held along the limit vector.
#[derive(Clone, Copy, Debug)]
struct Pid2d {
    g: PidGains,
    error: Vector2<f64>,
    derivative: Vector2<f64>,
    integrator: Vector2<f64>,
    reset: bool,
}

impl Pid2d {
    fn new(g: PidGains) -> Self {
        Pid2d {
            g,
            error: Vector2::zeros(),
            derivative: Vector2::zeros(),
            integrator: Vector2::zeros(),
            reset: true,
        }
    }

    fn update_all(
        &mut self,
        target: Vector2<f64>,
        meas: Vector2<f64>,
        dt: f64,
        limit: Vector2<f64>,
    ) -> Vector2<f64> {
        if !(target.iter().all(|v| v.is_finite()) && meas.iter().all(|v| v.is_finite())) {
            return self.error * self.g.p + self.integrator + self.derivative * self.g.d;
        }
        if self.reset {
            self.reset = false;
            self.error = target - meas;
            self.derivative = Vector2::zeros();
        } else {
            let last = self.error;
            self.error += ((target - meas) - self.error) * lowpass_alpha(dt, self.g.filt_e_hz);
            if dt > 0.0 {
                let d = (self.error - last) / dt;
                self.derivative += (d - self.derivative) * lowpass_alpha(dt, self.g.filt_d_hz);
            }
        }
        // update_i: no growth along a saturated direction.
        let mut delta = self.error * (self.g.i * dt);
        let l2 = limit.norm_squared();
        if l2 > 0.0 && delta.dot(&limit) > 0.0 {
            delta -= limit * (delta.dot(&limit) / l2);
        }
        self.integrator += delta;
        let n = self.integrator.norm();
        if n > self.g.imax && n > 0.0 {
            self.integrator *= self.g.imax / n;
        }
        self.error * self.g.p + self.integrator + self.derivative * self.g.d
    }
}

/// One axis-set of kinematic shaping: velocity follows its command with limited acceleration
/// and jerk (`shape_vel_accel`), position integrates it.
fn shape_vel(
    vel_cmd: f64,
    accel_ff: f64,
    vel: &mut f64,
    accel: &mut f64,
    accel_max: f64,
    jerk_max: f64,
    dt: f64,
) {
    let kv = if accel_max > 0.0 {
        jerk_max / accel_max
    } else {
        0.0
    };
    let want =
        (sqrt_controller(vel_cmd - *vel, kv, jerk_max, dt) + accel_ff).clamp(-accel_max, accel_max);
    let dj = jerk_max * dt;
    *accel = want.clamp(*accel - dj, *accel + dj);
    *vel += *accel * dt;
}

#[derive(Clone, Debug)]
pub struct PosControl {
    p: FcParams,
    pos_target: Vector3<f64>,
    vel_desired: Vector3<f64>,
    accel_desired: Vector3<f64>,
    offsets: OffsetPath,
    pid_vel_xy: Pid2d,
    pid_vel_z: Pid,
    pid_accel_z: Pid,
    limit_xy: Vector2<f64>,
    vel_z_control_ratio: f64,
    accel_target: Vector3<f64>,
    primed: bool,
}

/// The controller's outputs for one loop.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PosOutput {
    pub roll_rad: f64,
    pub pitch_rad: f64,
    /// Throttle in thrust units before angle boost (`thr_out`).
    pub throttle: f64,
}

impl PosControl {
    pub fn new(p: FcParams) -> PosControl {
        PosControl {
            p,
            pos_target: Vector3::zeros(),
            vel_desired: Vector3::zeros(),
            accel_desired: Vector3::zeros(),
            offsets: OffsetPath::default(),
            pid_vel_xy: Pid2d::new(p.vel_xy),
            pid_vel_z: Pid::new(p.vel_z),
            pid_accel_z: Pid::new(p.accel_z),
            limit_xy: Vector2::zeros(),
            vel_z_control_ratio: 1.0,
            accel_target: Vector3::zeros(),
            primed: false,
        }
    }

    /// Starts the targets at the vehicle's state, and the throttle integrator so that
    /// `throttle_now` is held (ArduCopter's `init_z_controller` does the same).
    pub fn init(
        &mut self,
        pos: Vector3<f64>,
        vel: Vector3<f64>,
        throttle_now: f64,
        throttle_hover: f64,
    ) {
        self.pos_target = pos;
        self.vel_desired = vel;
        self.accel_desired = Vector3::zeros();
        self.pid_accel_z
            .set_integrator(throttle_now - throttle_hover);
        self.primed = true;
    }

    pub fn is_initialised(&self) -> bool {
        self.primed
    }

    /// `set_posvelaccel_offset`: a new NED offset target, which the controller's offsets then
    /// follow as AC_PosControl's do (offsets.rs).
    pub fn set_posvelaccel_offset(
        &mut self,
        pos: Vector3<f64>,
        vel: Vector3<f64>,
        accel: Vector3<f64>,
    ) {
        self.offsets.set_target(pos, vel, accel);
    }

    /// The offsets the controller applies now: (position, velocity, acceleration), NED.
    pub fn offsets(&self) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let k = self.offsets.applied();
        (k.pos, k.vel, k.accel)
    }

    /// The offset target as the controller holds it now (the last call, advanced since).
    pub fn offset_targets(&self) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let k = self.offsets.target();
        (k.pos, k.vel, k.accel)
    }

    /// Moves the targets one loop towards `cmd`: position commands are approached with the
    /// speed, acceleration and jerk limits; velocity commands are followed with them; a full
    /// position+velocity(+acceleration) command is taken as given (a trajectory).
    pub fn input_guided(&mut self, cmd: &GuidedCommand, dt: f64) {
        let p = self.p;
        match (cmd.position_ned_m, cmd.velocity_ned_mps) {
            (Some(pos), Some(vel)) if pos.iter().chain(vel.iter()).all(|x| x.is_finite()) => {
                self.pos_target = pos;
                self.vel_desired = vel;
                self.accel_desired = cmd
                    .accel_ned_mps2
                    .filter(|a| a.iter().all(|x| x.is_finite()))
                    .unwrap_or_else(Vector3::zeros);
                return;
            }
            _ => {}
        }
        let accel_ff = cmd
            .accel_ned_mps2
            .filter(|a| a.iter().all(|x| x.is_finite()))
            .unwrap_or_else(Vector3::zeros);
        let vel_cmd = if let Some(pos) = cmd
            .position_ned_m
            .filter(|v| v.iter().all(|x| x.is_finite()))
        {
            let e = pos - self.pos_target;
            let exy = Vector2::new(e.x, e.y);
            let n = exy.norm();
            let sxy = if n > 0.0 {
                (sqrt_controller(n, p.pos_xy_p, p.accel_xy_mss, dt) / n).min(p.speed_xy_mps / n)
            } else {
                0.0
            };
            let vz = sqrt_controller(e.z, p.pos_z_p, p.accel_z_mss, dt)
                .clamp(-p.speed_up_mps, p.speed_down_mps);
            Vector3::new(exy.x * sxy, exy.y * sxy, vz)
        } else if let Some(v) = cmd
            .velocity_ned_mps
            .filter(|v| v.iter().all(|x| x.is_finite()))
        {
            v
        } else {
            Vector3::zeros()
        };
        for k in 0..3 {
            let (amax, jmax) = if k < 2 {
                (p.accel_xy_mss, p.jerk_xy_msss)
            } else {
                (p.accel_z_mss, p.jerk_z_msss)
            };
            let (mut v, mut a) = (self.vel_desired[k], self.accel_desired[k]);
            shape_vel(vel_cmd[k], accel_ff[k], &mut v, &mut a, amax, jmax, dt);
            self.pos_target[k] += (self.vel_desired[k] + v) * 0.5 * dt;
            self.vel_desired[k] = v;
            self.accel_desired[k] = a;
        }
    }

    /// `update_xy_controller` and `update_z_controller` for one loop. `accel_up_meas` is the
    /// measured vertical acceleration (up positive, gravity removed); `limit_upper/lower` the
    /// mixer's throttle limits.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        pos: &Vector3<f64>,
        vel: &Vector3<f64>,
        accel_up_meas: f64,
        yaw_rad: f64,
        throttle_hover: f64,
        limit_lower: bool,
        limit_upper: bool,
        dt: f64,
    ) -> PosOutput {
        let p = self.p;
        // update_offsets_NE/U run first, so this loop's targets carry this loop's offsets.
        self.offsets.step(
            &OffsetLimits {
                speed_xy_mps: p.speed_xy_mps,
                accel_xy_mss: p.accel_xy_mss,
                jerk_xy_msss: p.jerk_xy_msss,
                speed_up_mps: p.speed_up_mps,
                speed_down_mps: p.speed_down_mps,
                accel_z_mss: p.accel_z_mss,
                jerk_z_msss: p.jerk_z_msss,
            },
            dt,
        );
        let off = self.offsets.applied();
        // Horizontal.
        let target = self.pos_target + off.pos;
        let e = Vector2::new(target.x - pos.x, target.y - pos.y);
        let n = e.norm();
        let corr = if n > 0.0 {
            e * (sqrt_controller(n, p.pos_xy_p, p.accel_xy_mss, dt) / n)
        } else {
            Vector2::zeros()
        };
        let vel_target = corr
            + Vector2::new(
                self.vel_desired.x + off.vel.x,
                self.vel_desired.y + off.vel.y,
            );
        let mut accel =
            self.pid_vel_xy
                .update_all(vel_target, Vector2::new(vel.x, vel.y), dt, self.limit_xy);
        accel += Vector2::new(
            self.accel_desired.x + off.accel.x,
            self.accel_desired.y + off.accel.y,
        );
        let accel_max = GRAVITY_MSS * p.angle_max_rad.tan();
        self.limit_xy = accel;
        let an = accel.norm();
        if an > accel_max {
            accel *= accel_max / an;
        } else {
            self.limit_xy = Vector2::zeros();
        }
        // accel_NE_to_lean_angles.
        let (sy, cy) = yaw_rad.sin_cos();
        let fwd = accel.x * cy + accel.y * sy;
        let right = -accel.x * sy + accel.y * cy;
        let pitch = (-fwd / GRAVITY_MSS).atan();
        let roll = (right * pitch.cos() / GRAVITY_MSS).atan();

        // Vertical, up positive as ArduPilot computes it.
        let pos_err_up = -(target.z - pos.z);
        let vel_target_up = sqrt_controller(pos_err_up, p.pos_z_p, p.accel_z_mss, dt)
            - (self.vel_desired.z + off.vel.z);
        let vel_up = -vel.z;
        let accel_up =
            self.pid_vel_z
                .update_all(vel_target_up, vel_up, dt, limit_lower || limit_upper)
                - (self.accel_desired.z + off.accel.z);
        let thr =
            self.pid_accel_z
                .update_all(accel_up, accel_up_meas, dt, limit_lower || limit_upper)
                + throttle_hover;
        // Vertical health ratio for the throttle/attitude mix (AC_PosControl::update_z_controller).
        let err_ratio = self.pid_vel_z.error() / p.speed_down_mps.max(0.1);
        self.vel_z_control_ratio =
            (self.vel_z_control_ratio + dt * 0.1 * (0.5 - err_ratio)).clamp(0.0, 2.0);
        self.accel_target = Vector3::new(accel.x, accel.y, -accel_up);
        PosOutput {
            roll_rad: roll,
            pitch_rad: pitch,
            throttle: thr,
        }
    }

    pub fn vel_z_control_ratio(&self) -> f64 {
        self.vel_z_control_ratio.clamp(0.0, 1.0)
    }

    pub fn pos_target(&self) -> Vector3<f64> {
        self.pos_target + self.offsets.applied().pos
    }

    pub fn vel_desired(&self) -> Vector3<f64> {
        self.vel_desired
    }

    pub fn accel_target(&self) -> Vector3<f64> {
        self.accel_target
    }
}
