//! The flight controller's parameters, ArduCopter's names in the comments. Defaults are the
//! values the real SITL flights in tests/data/sitl flew with (their PARAM_VALUEs), which are
//! ArduCopter 4.7's defaults.

use super::pid::PidGains;
use crate::model::Vehicle;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FcParams {
    /// SCHED_LOOP_RATE.
    pub loop_rate_hz: f64,
    /// ATC_RAT_RLL_*, ATC_RAT_PIT_*, ATC_RAT_YAW_*.
    pub rate_roll: PidGains,
    pub rate_pitch: PidGains,
    pub rate_yaw: PidGains,
    /// ATC_ANG_RLL_P, ATC_ANG_PIT_P, ATC_ANG_YAW_P.
    pub angle_p: [f64; 3],
    /// ATC_ACCEL_R_MAX, ATC_ACCEL_P_MAX, ATC_ACCEL_Y_MAX, rad/s².
    pub accel_max_radss: [f64; 3],
    /// ATC_INPUT_TC, s.
    pub input_tc_s: f64,
    /// ATC_SLEW_YAW, rad/s.
    pub slew_yaw_radps: f64,
    /// ANGLE_MAX, rad.
    pub angle_max_rad: f64,
    /// ATC_THR_MIX_MIN, ATC_THR_MIX_MAX.
    pub thr_mix_min: f64,
    pub thr_mix_max: f64,
    /// ATC_ANGLE_BOOST.
    pub angle_boost: bool,
    /// PSC_POSXY_P, 1/s.
    pub pos_xy_p: f64,
    /// PSC_VELXY_*; output m/s², IMAX in m/s².
    pub vel_xy: PidGains,
    /// PSC_POSZ_P.
    pub pos_z_p: f64,
    /// PSC_VELZ_*.
    pub vel_z: PidGains,
    /// PSC_ACCZ_* expressed in SI: ArduPilot's gains act on cm/s² and scale by 0.001, so P and I
    /// here are 0.1 × the parameter and IMAX 0.001 × it (throttle units).
    pub accel_z: PidGains,
    /// WPNAV_ACCEL, WPNAV_ACCEL_Z (m/s²), WPNAV_SPEED, WPNAV_SPEED_UP, WPNAV_SPEED_DN (m/s),
    /// PSC_JERK_XY, PSC_JERK_Z (m/s³): the guided-mode kinematic limits.
    pub accel_xy_mss: f64,
    pub accel_z_mss: f64,
    pub speed_xy_mps: f64,
    pub speed_up_mps: f64,
    pub speed_down_mps: f64,
    pub jerk_xy_msss: f64,
    pub jerk_z_msss: f64,
    /// INS_GYRO_FILTER, INS_ACCEL_FILTER, Hz.
    pub gyro_filter_hz: f64,
    pub accel_filter_hz: f64,
    /// MOT_SPOOL_TIME, s.
    pub spool_time_s: f64,
    /// The motors' throttle filter cutoff the position controller asks for
    /// (POSCONTROL_THROTTLE_CUTOFF_FREQ_HZ), Hz.
    pub throttle_cutoff_hz: f64,
    /// MOT_HOVER_LEARN != 0.
    pub hover_learn: bool,
}

fn pid(p: f64, i: f64, d: f64, imax: f64, t: f64, e: f64, dd: f64) -> PidGains {
    PidGains {
        p,
        i,
        d,
        ff: 0.0,
        imax,
        filt_t_hz: t,
        filt_e_hz: e,
        filt_d_hz: dd,
    }
}

impl Default for FcParams {
    fn default() -> Self {
        let deg = std::f64::consts::PI / 180.0;
        FcParams {
            loop_rate_hz: 400.0,
            rate_roll: pid(0.135, 0.135, 0.0036, 0.5, 20.0, 0.0, 20.0),
            rate_pitch: pid(0.135, 0.135, 0.0036, 0.5, 20.0, 0.0, 20.0),
            rate_yaw: pid(0.30, 0.02, 0.0, 0.5, 20.0, 2.5, 20.0),
            angle_p: [4.5; 3],
            accel_max_radss: [1100.0 * deg, 1100.0 * deg, 270.0 * deg],
            input_tc_s: 0.15,
            slew_yaw_radps: 60.0 * deg,
            angle_max_rad: 30.0 * deg,
            thr_mix_min: 0.1,
            thr_mix_max: 0.5,
            angle_boost: true,
            pos_xy_p: 1.0,
            vel_xy: pid(2.0, 1.0, 0.25, 10.0, 0.0, 5.0, 5.0),
            pos_z_p: 1.0,
            vel_z: pid(5.0, 0.0, 0.0, 10.0, 0.0, 5.0, 0.0),
            accel_z: pid(0.05, 0.1, 0.0, 0.8, 0.0, 20.0, 0.0),
            accel_xy_mss: 2.5,
            accel_z_mss: 1.0,
            speed_xy_mps: 10.0,
            speed_up_mps: 2.5,
            speed_down_mps: 1.5,
            jerk_xy_msss: 5.0,
            jerk_z_msss: 5.0,
            gyro_filter_hz: 20.0,
            accel_filter_hz: 20.0,
            spool_time_s: 0.5,
            throttle_cutoff_hz: 2.0,
            hover_learn: true,
        }
    }
}

/// Angular acceleration per unit rate-controller output on each axis, rad/s², for `vehicle`
/// flying its own nominal factors.
pub fn control_authority(vehicle: &Vehicle) -> [f64; 3] {
    let b0 = vehicle.b0();
    let f = vehicle.nominal_factors();
    let inertia = vehicle.inertia();
    let mut out = [0.0; 3];
    for (axis, o) in out.iter_mut().enumerate() {
        let mut m = 0.0;
        for (i, r) in f.rows().iter().enumerate() {
            let fac = [r.roll, r.pitch, r.yaw][axis] as f64;
            m += fac * b0[(axis + 1, i)];
        }
        *o = m / inertia[(axis, axis)];
    }
    out
}

/// SITL's `octa` authority (params/sitl-octa.toml), the plant ArduCopter's defaults fly in SITL.
const SITL_OCTA_AUTHORITY: [f64; 3] = [287.372, 287.372, 7.9147];

impl FcParams {
    /// Defaults with the rate-loop gains (P, I, D, IMAX up to 1) rescaled so that `vehicle`'s
    /// rate loops have the loop gain the defaults have on SITL's octa, times the vehicle file's
    /// `[fc] rate_loop_gain` (a stand-in for the tune a real vehicle gets). For sitl-octa the
    /// scale is exactly 1.
    pub fn for_vehicle(vehicle: &Vehicle) -> FcParams {
        let mut p = FcParams::default();
        let a = control_authority(vehicle);
        let tune = vehicle.fc_tune.rate_loop_gain;
        let scale = |k: usize| {
            let s = SITL_OCTA_AUTHORITY[k] / a[k];
            let s = if (s - 1.0).abs() < 1e-3 || !s.is_finite() {
                1.0
            } else {
                s
            };
            s * tune
        };
        for (k, g) in [&mut p.rate_roll, &mut p.rate_pitch, &mut p.rate_yaw]
            .into_iter()
            .enumerate()
        {
            let s = scale(k);
            g.p *= s;
            g.i *= s;
            g.d *= s;
            g.imax = (g.imax * s).min(1.0);
        }
        p
    }
}
