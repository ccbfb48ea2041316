//! The flights the tests share: a fresh vehicle up to a 10 m hover, and a program of motor
//! failures in hover and in forward flight injected through SITL's SIM_ENGINE_* parameters.

use super::bridge::Bridge;
use super::gcs::{Gcs, ParamEcho, Setpoint};
use super::sitl::{locate, Frame, Sitl, OCTA};

pub const ALTITUDE_M: f64 = 10.0;
pub const FORWARD_MPS: f64 = 6.0;

/// A SITL and its ground station, flying or about to.
pub struct Vehicle {
    // Field order is drop order: the link goes before the process behind it.
    pub gcs: Gcs,
    pub sitl: Sitl,
    pub label: String,
}

impl Vehicle {
    /// A fresh SITL recording its truth; `None` when the test is skipped (no SITL outside CI).
    pub fn boot(label: &str) -> Option<Vehicle> {
        Vehicle::boot_frame(label, &OCTA)
    }

    /// As [`Vehicle::boot`], for `frame`. A layout other than the script's default is set as
    /// a user sets it: NFFT_FRAME by PARAM_SET once the script has made it, then a reboot.
    pub fn boot_frame(label: &str, frame: &Frame) -> Option<Vehicle> {
        let bin = locate(label)?;
        let mut sitl = Sitl::start_frame(&bin, label, frame);
        let mut gcs = Gcs::connect(sitl.gcs_port(), sitl.speedup, label);
        if frame.nfft_frame != 0 {
            gcs.wait_for(30.0, "the mixer script's parameters", |t| {
                !t.texts_from(super::gcs::AUTOPILOT, "NFFT:", 0).is_empty()
            });
            let echo = gcs.param_set("NFFT_FRAME", f32::from(frame.nfft_frame));
            assert_eq!(
                echo.value,
                f32::from(frame.nfft_frame),
                "[{label}] NFFT_FRAME"
            );
            // AP_Param writes eeprom.bin from its I/O thread: give it a moment of vehicle time.
            gcs.fly_for(2.0);
            drop(gcs);
            sitl.restart();
            gcs = Gcs::connect(sitl.gcs_port(), sitl.speedup, label);
        }
        gcs.record_truth();
        Some(Vehicle {
            gcs,
            sitl,
            label: label.to_string(),
        })
    }

    /// GUIDED, armed as soon as the EKF allows, climbed to 10 m and holding there.
    pub fn take_off(&self) -> [f64; 3] {
        // GUIDED only once the EKF uses GPS: set earlier, the take-off after arming was
        // refused on SITL (MAV_RESULT_FAILED, for 10 s, until the auto-disarm).
        self.gcs.wait_gps(120.0);
        self.gcs.guided();
        self.gcs.arm_when_ready(120.0);
        self.gcs.takeoff(ALTITUDE_M)
    }

    /// Waits for the mixer script's boot line: the bridge's pre-flight needs its parameters.
    pub fn wait_scripts(&self) -> u64 {
        self.gcs
            .wait_for(30.0, "\"NFFT: mixer ready\" from the autopilot", |t| {
                !t.texts_from(super::gcs::AUTOPILOT, "NFFT: mixer ready", 0)
                    .is_empty()
            })
    }

    /// `nfft run` started and through its pre-flight ("NFFT: bridge up" routed to SERIAL0);
    /// returns it with the vehicle time of that line.
    pub fn start_bridge(&self, name: &str) -> (Bridge, u64) {
        let before = self
            .gcs
            .truth()
            .texts_from(super::gcs::COMPANION, "NFFT: bridge up", 0)
            .len();
        let mut bridge = Bridge::start(&self.sitl, name);
        let up = self
            .gcs
            .wait_for(20.0, "\"NFFT: bridge up\" (pre-flight passed)", |t| {
                t.texts_from(super::gcs::COMPANION, "NFFT: bridge up", 0)
                    .len()
                    > before
            });
        assert!(bridge.running(), "nfft run exited:\n{}", bridge.output());
        (bridge, up)
    }

    pub fn vehicle_texts(&self, containing: &str) -> Vec<String> {
        self.gcs
            .truth()
            .texts_from(super::gcs::AUTOPILOT, containing, 0)
            .into_iter()
            .map(|t| t.text)
            .collect()
    }
}

impl Drop for Vehicle {
    // The truth goes beside the SITL's files, which are kept when a test fails.
    fn drop(&mut self) {
        self.gcs.save(&self.sitl.dir);
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Regime {
    Hover,
    Forward,
}

impl Regime {
    pub fn name(self) -> &'static str {
        match self {
            Regime::Hover => "hover",
            Regime::Forward => "forward",
        }
    }
}

#[derive(Clone, Debug)]
pub struct FailureRecord {
    pub motor: u8,
    pub regime: Regime,
    /// The SIM_ENGINE_FAIL echoes: the failure began and ended between each one's
    /// neighbouring telemetry samples.
    pub onset: ParamEcho,
    pub clear: ParamEcho,
    pub setpoint: Setpoint,
}

impl FailureRecord {
    /// Earliest vehicle time the motor can have died: latencies measured from here are upper
    /// bounds.
    pub fn onset_ms(&self) -> u64 {
        self.onset.after_ms
    }

    pub fn clear_ms(&self) -> u64 {
        self.clear.after_ms
    }

    /// How well the onset is known: the gap between the telemetry either side of the echo.
    pub fn onset_uncertainty_ms(&self) -> u64 {
        self.onset.before_ms.unwrap_or(self.onset.after_ms) - self.onset.after_ms
    }
}

/// Fails `motor` (SERVOn, bit n−1) completely for `fail_s`, then restores it and flies on for
/// `recover_s`, all on the setpoint being flown.
pub fn fail_motor(gcs: &Gcs, motor: u8, fail_s: f64, recover_s: f64) -> (ParamEcho, ParamEcho) {
    let onset = gcs.param_set("SIM_ENGINE_FAIL", (1u32 << (motor - 1)) as f32);
    gcs.fly_for(fail_s);
    let clear = gcs.param_set("SIM_ENGINE_FAIL", 0.0);
    gcs.fly_for(recover_s);
    (onset, clear)
}

/// Hover failures at the hold point, then forward-flight failures on straight legs flown
/// alternately north and south at [`FORWARD_MPS`], each leg long enough to be at speed before
/// the failure.
pub fn fly_failure_program(
    gcs: &Gcs,
    hold: [f64; 3],
    plan: &[(u8, Regime)],
    fail_s: f64,
    recover_s: f64,
) -> Vec<FailureRecord> {
    fly_failure_program_at(gcs, hold, plan, fail_s, recover_s, FORWARD_MPS)
}

/// As [`fly_failure_program`], with the forward legs at `forward_mps`.
pub fn fly_failure_program_at(
    gcs: &Gcs,
    hold: [f64; 3],
    plan: &[(u8, Regime)],
    fail_s: f64,
    recover_s: f64,
    forward_mps: f64,
) -> Vec<FailureRecord> {
    // SIM_ENGINE_MUL 0 before any SIM_ENGINE_FAIL: a complete failure, not a weak motor.
    gcs.param_set("SIM_ENGINE_MUL", 0.0);
    let mut hold = hold;
    let mut north = true;
    let mut out = Vec::new();
    for &(motor, regime) in plan {
        let setpoint = match regime {
            Regime::Hover => {
                let yaw = 0.0;
                let sp = Setpoint::Hold { ned: hold, yaw };
                gcs.set_setpoint(Some(sp));
                gcs.fly_for(5.0);
                sp
            }
            Regime::Forward => {
                let dir = if north { 1.0 } else { -1.0 };
                north = !north;
                let yaw = if dir > 0.0 { 0.0 } else { std::f64::consts::PI };
                gcs.set_setpoint(Some(Setpoint::Hold { ned: hold, yaw }));
                gcs.fly_for(4.0);
                let sp = Setpoint::Line {
                    ned: hold,
                    vel: [dir * forward_mps, 0.0, 0.0],
                    t0_ms: gcs.now_ms(),
                    yaw,
                };
                gcs.set_setpoint(Some(sp));
                gcs.fly_for(9.0);
                sp
            }
        };
        let (onset, clear) = fail_motor(gcs, motor, fail_s, recover_s);
        if regime == Regime::Forward {
            let (p, _, _) = setpoint.at(gcs.now_ms());
            hold = p;
        }
        out.push(FailureRecord {
            motor,
            regime,
            onset,
            clear,
            setpoint,
        });
    }
    let yaw = 0.0;
    gcs.set_setpoint(Some(Setpoint::Hold { ned: hold, yaw }));
    out
}

/// A straight leg at steady speed: (from_ms, to_ms, commanded speed m/s).
/// A parachute as ArduPilot's own autotest fits one: CHUTE_ENABLED 1, CHUTE_TYPE 10 (a servo)
/// on SERVO9, then SITL's parachute model watching pin 9.
pub fn fit_parachute(gcs: &Gcs) {
    for (name, value) in [
        ("CHUTE_ENABLED", 1.0),
        ("CHUTE_TYPE", 10.0),
        ("SERVO9_FUNCTION", 27.0),
    ] {
        gcs.param_set(name, value);
    }
    // The release servo reaches its off position before the simulation watches the pin, else
    // SITL counts the start-up as a release (ArduPilot's plane autotest does the same).
    gcs.fly_for(2.0);
    gcs.param_set("SIM_PARA_PIN", 9.0);
    gcs.param_set("SIM_PARA_ENABLE", 1.0);
}

pub type Leg = (u64, u64, f64);

/// Flies from `at` along `dir` (unit, horizontal) for `dist_m` at `speed` with the nose along
/// the leg, then holds the end point; returns the end point and the leg's steady part (from
/// one second after the speed-up to the end).
pub fn fly_leg(gcs: &Gcs, at: [f64; 3], dir: [f64; 2], dist_m: f64, speed: f64) -> ([f64; 3], Leg) {
    let yaw = dir[1].atan2(dir[0]);
    gcs.set_setpoint(Some(Setpoint::Hold { ned: at, yaw }));
    gcs.fly_for(3.0);
    let t0 = gcs.now_ms();
    gcs.set_setpoint(Some(Setpoint::Line {
        ned: at,
        vel: [dir[0] * speed, dir[1] * speed, 0.0],
        t0_ms: t0,
        yaw,
    }));
    let ramp_s = speed / super::gcs::LINE_ACCEL_MSS;
    let end = gcs.fly_for(dist_m / speed + ramp_s / 2.0);
    let to = [at[0] + dir[0] * dist_m, at[1] + dir[1] * dist_m, at[2]];
    gcs.set_setpoint(Some(Setpoint::Hold { ned: to, yaw }));
    (to, (t0 + ((ramp_s + 1.0) * 1000.0) as u64, end, speed))
}

/// A square of `side_m` at `speed` with the nose along each leg, back to the start.
pub fn fly_square(gcs: &Gcs, start: [f64; 3], side_m: f64, speed: f64) -> Vec<Leg> {
    let dirs: [[f64; 2]; 4] = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]];
    let mut at = start;
    let mut legs = Vec::new();
    for d in dirs {
        let (to, leg) = fly_leg(gcs, at, d, side_m, speed);
        at = to;
        legs.push(leg);
    }
    gcs.fly_for(2.0);
    legs
}

/// The worst ground-speed error on the steady part of each leg, m/s.
pub fn speed_error(truth: &super::gcs::Truth, legs: &[Leg]) -> f64 {
    legs.iter()
        .flat_map(|&(a, b, v)| {
            truth
                .position
                .iter()
                .filter(move |p| p.t_ms >= a && p.t_ms <= b)
                .map(move |p| (p.vel[0].hypot(p.vel[1]) - v).abs())
        })
        .fold(0.0, f64::max)
}
