//! AC_PosControl's position/velocity/acceleration offsets (`update_offsets_NE` and
//! `update_offsets_U`), which is what `poscontrol:set_posvelaccel_offset` feeds.
//!
//! Why it is modelled and not just added: ArduCopter does not add an acceleration offset to
//! its command as a force feed-forward. The call sets an offset *target*; each loop the
//! horizontal target is advanced as a trajectory (its velocity grows by its acceleration), and
//! the applied offset follows the target through the same jerk-limited shaper the guidance
//! uses, with its correction limited to the guidance's acceleration limit. So a held offset
//! smaller than that limit ends as a steady *position* offset, and one larger than it never
//! settles: its velocity keeps growing, which is what flew real SITL's 6 m/s legs at 8–10 m/s
//! (docs/sitl.md). Plain synchronous code; NED in and out, ArduPilot's NEU (up) inside for z.
//!
//! Simplification: the offset state ignores the controller's limit vector (ArduPilot stops
//! integrating the offset along a saturated direction); the offsets here are small enough
//! that the controller is not saturated by them.

use nalgebra::{Vector2, Vector3};

use super::pid::sqrt_controller;

/// POSCONTROL_POSVELACCEL_OFFSET_TARGET_TIMEOUT_MS: a target not renewed for this long is
/// zeroed (and the offset shaped back to zero).
pub const OFFSET_TARGET_TIMEOUT_S: f64 = 3.0;
/// AP_Math/control.h CORNER_ACCELERATION_RATIO: 1/√2 of the limit stays for the cross
/// component of a shaped acceleration.
const CORNER_ACCELERATION_RATIO: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// The guidance limits the offset shaper runs with (AC_PosControl's `_vel_max_ne_ms`,
/// `_accel_max_ne_mss`, `_jerk_max_ne_msss` and their U counterparts), all positive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OffsetLimits {
    pub speed_xy_mps: f64,
    pub accel_xy_mss: f64,
    pub jerk_xy_msss: f64,
    pub speed_up_mps: f64,
    pub speed_down_mps: f64,
    pub accel_z_mss: f64,
    pub jerk_z_msss: f64,
}

/// Position, velocity and acceleration of one kinematic path, NED.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Kinematics {
    pub pos: Vector3<f64>,
    pub vel: Vector3<f64>,
    pub accel: Vector3<f64>,
}

#[derive(Clone, Debug, Default)]
pub struct OffsetPath {
    target: Kinematics,
    state: Kinematics,
    since_set_s: f64,
    ever_set: bool,
}

impl OffsetPath {
    /// `set_posvelaccel_offset`: a new target; non-finite input is refused (target kept).
    pub fn set_target(&mut self, pos: Vector3<f64>, vel: Vector3<f64>, accel: Vector3<f64>) {
        let ok = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
        if ok(&pos) && ok(&vel) && ok(&accel) {
            self.target = Kinematics { pos, vel, accel };
            self.since_set_s = 0.0;
            self.ever_set = true;
        }
    }

    /// What the controller adds to its targets this loop.
    pub fn applied(&self) -> Kinematics {
        self.state
    }

    /// The target as the controller holds it now (advanced since the call, zero after the
    /// time-out).
    pub fn target(&self) -> Kinematics {
        self.target
    }

    /// One controller loop of `dt` seconds.
    pub fn step(&mut self, lim: &OffsetLimits, dt: f64) {
        if !(dt > 0.0) {
            return;
        }
        if !self.ever_set {
            return;
        }
        self.since_set_s += dt;
        if self.since_set_s > OFFSET_TARGET_TIMEOUT_S {
            self.target = Kinematics::default();
        }
        // NE: the target is itself a trajectory, then the state moves and is re-shaped.
        let (mut tp, mut tv, ta) = (
            xy(self.target.pos),
            xy(self.target.vel),
            xy(self.target.accel),
        );
        advance_xy(&mut tp, &mut tv, ta, dt);
        let (mut sp, mut sv, mut sa) =
            (xy(self.state.pos), xy(self.state.vel), xy(self.state.accel));
        advance_xy(&mut sp, &mut sv, sa, dt);
        shape_pos_vel_accel_xy(
            tp,
            tv,
            ta,
            sp,
            sv,
            &mut sa,
            lim.speed_xy_mps,
            lim.accel_xy_mss,
            lim.jerk_xy_msss,
            dt,
        );
        // U: the target is held as set; only the state moves. Up is positive here.
        let (tpu, tvu, tau) = (-self.target.pos.z, -self.target.vel.z, -self.target.accel.z);
        let (mut spu, mut svu, mut sau) =
            (-self.state.pos.z, -self.state.vel.z, -self.state.accel.z);
        spu += svu * dt + 0.5 * sau * dt * dt;
        svu += sau * dt;
        shape_pos_vel_accel(
            tpu,
            tvu,
            tau,
            spu,
            svu,
            &mut sau,
            (-lim.speed_down_mps, lim.speed_up_mps),
            (-lim.accel_z_mss, lim.accel_z_mss),
            lim.jerk_z_msss,
            dt,
        );
        self.target.pos = Vector3::new(tp.x, tp.y, self.target.pos.z);
        self.target.vel = Vector3::new(tv.x, tv.y, self.target.vel.z);
        self.state = Kinematics {
            pos: Vector3::new(sp.x, sp.y, -spu),
            vel: Vector3::new(sv.x, sv.y, -svu),
            accel: Vector3::new(sa.x, sa.y, -sau),
        };
    }
}

fn xy(v: Vector3<f64>) -> Vector2<f64> {
    Vector2::new(v.x, v.y)
}

/// `update_pos_vel_accel_xy` without a limit vector.
fn advance_xy(pos: &mut Vector2<f64>, vel: &mut Vector2<f64>, accel: Vector2<f64>, dt: f64) {
    *pos += *vel * dt + accel * (0.5 * dt * dt);
    *vel += accel * dt;
}

fn limit_length(v: Vector2<f64>, max: f64) -> Vector2<f64> {
    let n = v.norm();
    if max > 0.0 && n > max {
        v * (max / n)
    } else {
        v
    }
}

fn sqrt_controller_xy(error: Vector2<f64>, p: f64, second_ord_lim: f64, dt: f64) -> Vector2<f64> {
    let n = error.norm();
    if n > 0.0 {
        error * (sqrt_controller(n, p, second_ord_lim, dt) / n)
    } else {
        Vector2::zeros()
    }
}

fn shape_accel_xy(input: Vector2<f64>, accel: &mut Vector2<f64>, jerk_max: f64, dt: f64) {
    *accel += limit_length(input - *accel, jerk_max * dt);
}

/// AP_Math `shape_vel_accel_xy` with `limit_total_accel` false, as the offsets use it.
fn shape_vel_accel_xy(
    vel_input: Vector2<f64>,
    accel_input: Vector2<f64>,
    vel: Vector2<f64>,
    accel: &mut Vector2<f64>,
    accel_max: f64,
    jerk_max: f64,
    dt: f64,
) {
    if !(accel_max > 0.0 && jerk_max > 0.0) {
        return;
    }
    let mut correction = sqrt_controller_xy(vel_input - vel, jerk_max / accel_max, jerk_max, dt);
    let n = vel_input.norm();
    if n == 0.0 {
        correction = limit_length(correction, accel_max);
    } else {
        let unit = vel_input / n;
        let mut along = unit.dot(&correction);
        let mut cross = correction - unit * along;
        if along * along <= cross.norm_squared() {
            correction = limit_length(correction, accel_max);
        } else {
            cross = limit_length(cross, CORNER_ACCELERATION_RATIO * accel_max);
            let room = (accel_max * accel_max - cross.norm_squared())
                .max(0.0)
                .sqrt();
            along = along.clamp(-room, room);
            correction = cross + unit * along;
        }
    }
    shape_accel_xy(correction + accel_input, accel, jerk_max, dt);
}

/// AP_Math `shape_pos_vel_accel_xy` with `limit_total` false.
#[allow(clippy::too_many_arguments)]
fn shape_pos_vel_accel_xy(
    pos_input: Vector2<f64>,
    vel_input: Vector2<f64>,
    accel_input: Vector2<f64>,
    pos: Vector2<f64>,
    vel: Vector2<f64>,
    accel: &mut Vector2<f64>,
    vel_max: f64,
    accel_max: f64,
    jerk_max: f64,
    dt: f64,
) {
    if !(accel_max > 0.0 && jerk_max > 0.0) {
        return;
    }
    let correction = limit_length(
        sqrt_controller_xy(
            pos_input - pos,
            0.5 * jerk_max / accel_max,
            0.5 * accel_max,
            dt,
        ),
        vel_max,
    );
    shape_vel_accel_xy(
        correction + vel_input,
        accel_input,
        vel,
        accel,
        accel_max,
        jerk_max,
        dt,
    );
}

/// AP_Math `shape_pos_vel_accel` (one axis) with `limit_total` false; `vel` and `accel` limits
/// are (min, max) with min < 0 < max.
#[allow(clippy::too_many_arguments)]
fn shape_pos_vel_accel(
    pos_input: f64,
    vel_input: f64,
    accel_input: f64,
    pos: f64,
    vel: f64,
    accel: &mut f64,
    (vel_min, vel_max): (f64, f64),
    (accel_min, accel_max): (f64, f64),
    jerk_max: f64,
    dt: f64,
) {
    if !(accel_min < 0.0 && accel_max > 0.0 && jerk_max > 0.0) {
        return;
    }
    let pos_error = pos_input - pos;
    // The square-root controller brakes towards the set-point, so the limit against the error's
    // direction sets its gain.
    let (accel_tc_max, kpv) = if pos_error > 0.0 {
        (-0.5 * accel_min, 0.5 * jerk_max / -accel_min)
    } else {
        (0.5 * accel_max, 0.5 * jerk_max / accel_max)
    };
    let mut vel_target = sqrt_controller(pos_error, kpv, accel_tc_max, dt);
    if vel_min < 0.0 || vel_max > 0.0 {
        vel_target = vel_target.clamp(vel_min, vel_max);
    }
    vel_target += vel_input;
    let vel_error = vel_target - vel;
    let kpa = if vel_error > 0.0 {
        jerk_max / accel_max
    } else {
        jerk_max / -accel_min
    };
    let accel_target =
        sqrt_controller(vel_error, kpa, jerk_max, dt).clamp(accel_min, accel_max) + accel_input;
    *accel += (accel_target - *accel).clamp(-jerk_max * dt, jerk_max * dt);
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.0025;

    fn limits() -> OffsetLimits {
        OffsetLimits {
            speed_xy_mps: 10.0,
            accel_xy_mss: 2.5,
            jerk_xy_msss: 5.0,
            speed_up_mps: 2.5,
            speed_down_mps: 1.5,
            accel_z_mss: 2.5,
            jerk_z_msss: 5.0,
        }
    }

    /// Re-issues (0, 0, a) every 10 ms for `secs`, as nfft_mixer.lua does.
    fn hold(path: &mut OffsetPath, a: Vector3<f64>, secs: f64) {
        let steps = (secs / DT).round() as usize;
        for k in 0..steps {
            if k % 4 == 0 {
                path.set_target(Vector3::zeros(), Vector3::zeros(), a);
            }
            path.step(&limits(), DT);
        }
    }

    #[test]
    fn a_held_offset_below_the_limit_settles_as_a_position_offset() {
        let mut p = OffsetPath::default();
        hold(&mut p, Vector3::new(1.5, 0.0, 0.0), 20.0);
        let s = p.applied();
        // Equilibrium: the correction cancels the input, so nothing is left as acceleration or
        // speed; what stays is a displacement along the offset.
        assert!(s.accel.norm() < 0.02, "{s:?}");
        assert!(s.vel.norm() < 0.02, "{s:?}");
        assert!(s.pos.x > 0.3, "{s:?}");
        // Its rise is jerk-limited: after 0.1 s at most 5 m/s³ × 0.1 s.
        let mut q = OffsetPath::default();
        hold(&mut q, Vector3::new(1.5, 0.0, 0.0), 0.1);
        assert!(q.applied().accel.x <= 0.5 + 1e-9, "{:?}", q.applied());
        assert!(q.applied().accel.x > 0.4, "{:?}", q.applied());
    }

    #[test]
    fn a_held_offset_above_the_limit_becomes_speed() {
        let mut p = OffsetPath::default();
        hold(&mut p, Vector3::new(3.0, 0.0, 0.0), 10.0);
        let s = p.applied();
        // The correction cannot exceed 2.5 m/s², so 0.5 m/s² is left and integrates.
        assert!(s.vel.x > 3.0, "{s:?}");
        assert!((s.accel.x - 0.5).abs() < 0.05, "{s:?}");
    }

    #[test]
    fn the_offset_returns_to_zero_after_the_time_out() {
        let mut p = OffsetPath::default();
        hold(&mut p, Vector3::new(1.0, -1.0, -0.5), 5.0);
        assert!(p.applied().pos.norm() > 0.1);
        for _ in 0..((OFFSET_TARGET_TIMEOUT_S + 15.0) / DT) as usize {
            p.step(&limits(), DT);
        }
        assert_eq!(p.target(), Kinematics::default());
        let s = p.applied();
        assert!(s.pos.norm() < 0.01 && s.vel.norm() < 0.01, "{s:?}");
    }

    #[test]
    fn vertical_offsets_use_the_up_and_down_limits() {
        let mut p = OffsetPath::default();
        // A position offset 3 m down: approached no faster than the descent limit.
        let mut fastest: f64 = 0.0;
        for k in 0..(6.0 / DT) as usize {
            if k % 4 == 0 {
                p.set_target(
                    Vector3::new(0.0, 0.0, 3.0),
                    Vector3::zeros(),
                    Vector3::zeros(),
                );
            }
            p.step(&limits(), DT);
            fastest = fastest.max(p.applied().vel.z);
        }
        assert!(fastest <= 1.5 + 0.2, "descended at {fastest} m/s");
        assert!((p.applied().pos.z - 3.0).abs() < 0.1, "{:?}", p.applied());
        // Non-finite input is refused.
        p.set_target(
            Vector3::new(f64::NAN, 0.0, 0.0),
            Vector3::zeros(),
            Vector3::zeros(),
        );
        assert_eq!(p.target().pos.z, 3.0);
    }
}
