//! Issue #17 on real ArduCopter SITL: ten minutes of nominal but aggressive flight on the quad-X
//! (SITL's `x` model) carrying the parachute of tests/sitl_parachute.rs, with `nfft run` and
//! `[on_uncontrollable] action = "parachute"` attached. Gusty wind (SIM_WIND_SPD 5 m/s,
//! SIM_WIND_TURB 2 m/s), sprints to 10 m/s with 90° and 180° turns at speed and the nose along
//! the track, yaw swings of 166°, climbs and descents at 2.5 m/s, all above CHUTE_ALT_MIN. No
//! motor fails. Asserted: no release (neither the bridge's nor ArduCopter's crash check), no
//! identification, no uncontrollable call, the vehicle still flying; and that the flight was
//! the aggressive one asked for (tilt, ground speed and yaw rate reached), so that "nothing
//! happened" is not the result of flying gently.

mod sitl_support;

use sitl_support::bridge::{parachute_estimator, Bridge};
use sitl_support::flight::{fit_parachute, Vehicle};
use sitl_support::gcs::{Gcs, Setpoint, AUTOPILOT, COMPANION};
use sitl_support::metrics::excursion;
use sitl_support::sitl::QUAD_X;

const FLIGHT_S: f64 = 600.0;
const HOVER_M: f64 = 20.0;
const SPRINT_MPS: f64 = 10.0;
const SPRINT_S: f64 = 8.0;
const CLIMB_MPS: f64 = 2.5;

/// A straight line from where the vehicle is now, nose along it when it is horizontal.
fn line(gcs: &Gcs, vel: [f64; 3], yaw: f64, s: f64) {
    gcs.set_setpoint(Some(Setpoint::Line {
        ned: gcs.position(),
        vel,
        t0_ms: gcs.now_ms(),
        yaw,
    }));
    gcs.fly_for(s);
}

fn sprint(gcs: &Gcs, dir: [f64; 2]) {
    let yaw = dir[1].atan2(dir[0]);
    line(
        gcs,
        [dir[0] * SPRINT_MPS, dir[1] * SPRINT_MPS, 0.0],
        yaw,
        SPRINT_S,
    );
}

fn hold(gcs: &Gcs, at: [f64; 3], yaw: f64, s: f64) {
    gcs.set_setpoint(Some(Setpoint::Hold { ned: at, yaw }));
    gcs.fly_for(s);
}

/// One lap of the program, about 75 s, back over `home`.
fn lap(gcs: &Gcs, home: [f64; 3]) {
    hold(gcs, home, 0.0, 6.0);
    for yaw in [2.9, 0.0, -2.9, 0.0] {
        hold(gcs, home, yaw, 3.0);
    }
    // A square flown without stopping: each corner a 90° turn from full speed.
    for dir in [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]] {
        sprint(gcs, dir);
    }
    // Out and straight back: a 180° reversal at full speed.
    sprint(gcs, [0.0, 1.0]);
    sprint(gcs, [0.0, -1.0]);
    hold(gcs, home, 0.0, 6.0);
    line(gcs, [0.0, 0.0, -CLIMB_MPS], 0.0, 4.0);
    line(gcs, [0.0, 0.0, CLIMB_MPS], 0.0, 4.0);
}

#[test]
fn ten_minutes_of_aggressive_quad_flight_release_nothing() {
    let Some(v) = Vehicle::boot_frame("quad-nominal", &QUAD_X) else {
        return;
    };
    let gcs = &v.gcs;
    v.wait_scripts();
    let mut bridge = Bridge::start_for_with(
        &v.sitl,
        "bridge",
        &v.sitl.companion_connect(),
        QUAD_X.vehicle,
        &parachute_estimator(&v.sitl.dir),
    );
    gcs.wait_for(20.0, "\"NFFT: bridge up\"", |t| {
        !t.texts_from(COMPANION, "NFFT: bridge up", 0).is_empty()
    });
    fit_parachute(gcs);
    for (name, value) in [
        ("SIM_WIND_SPD", 5.0),
        ("SIM_WIND_DIR", 60.0),
        ("SIM_WIND_TURB", 2.0),
    ] {
        gcs.param_set(name, value);
    }
    gcs.wait_gps(120.0);
    gcs.guided();
    gcs.arm_when_ready(120.0);
    let home = gcs.takeoff(HOVER_M);
    let start = gcs.now_ms();
    let mut laps = 0;
    while (gcs.now_ms() - start) as f64 / 1e3 < FLIGHT_S {
        lap(gcs, home);
        laps += 1;
    }
    let end = gcs.now_ms();
    gcs.save(&v.sitl.dir);
    let t = gcs.truth();
    let released: Vec<_> = ["Parachute", "BANG"]
        .iter()
        .flat_map(|text| t.texts_from(AUTOPILOT, text, start))
        .map(|x| x.text)
        .collect();
    let bridge_said: Vec<_> = ["cannot fly it", "failed", "ambiguous"]
        .iter()
        .flat_map(|text| t.texts_from(COMPANION, text, start))
        .map(|x| x.text)
        .collect();
    let e = excursion(
        &t,
        &Setpoint::Hold {
            ned: home,
            yaw: 0.0,
        },
        start,
        end,
    );
    let (tilt, yaw_rate) = (e.abs_tilt_deg, e.worst_yaw_rate_dps);
    let speed = t
        .position
        .iter()
        .filter(|p| p.t_ms >= start)
        .map(|p| p.vel[0].hypot(p.vel[1]))
        .fold(0.0, f64::max);
    let lowest = t
        .altitude
        .iter()
        .filter(|(at, _)| *at >= start)
        .fold(f64::INFINITY, |m, (_, a)| m.min(*a));
    eprintln!(
        "quad nominal: {:.1} s of flight in {laps} laps; peak tilt {tilt:.1} deg, peak ground speed {speed:.1} m/s, worst yaw rate {yaw_rate:.0} deg/s, lowest {lowest:.1} m above home; autopilot release texts {released:?}; bridge texts {bridge_said:?}; bridge events {:?}",
        (end - start) as f64 / 1e3,
        bridge.events()
    );
    assert!(
        (end - start) as f64 / 1e3 >= FLIGHT_S,
        "only {} ms of flight",
        end - start
    );
    assert!(released.is_empty(), "released: {released:?}");
    assert!(bridge_said.is_empty(), "the bridge said {bridge_said:?}");
    assert!(
        bridge.events().is_empty(),
        "bridge events: {:?}",
        bridge.events()
    );
    assert!(bridge.running(), "nfft run exited:\n{}", bridge.output());
    assert!(t.armed, "disarmed in flight");
    assert!(lowest > 10.0, "came down to {lowest:.1} m");
    // The flight was the aggressive one asked for.
    assert!(tilt >= 20.0, "peak tilt only {tilt:.1} deg");
    assert!(speed >= 8.0, "peak ground speed only {speed:.1} m/s");
    assert!(yaw_rate >= 45.0, "worst yaw rate only {yaw_rate:.0} deg/s");
}
