//! Issue #17 on real ArduCopter SITL: a quad-X (SITL's `x` model, FRAME_CLASS 17 through
//! nfft_mixer.lua with NFFT_FRAME 2) carrying a parachute, set up as ArduPilot's own parachute
//! autotest sets it up (CHUTE_ENABLED 1, CHUTE_TYPE 10 on SERVO9, SITL's SIM_PARA on pin 9),
//! loses motor 1 in a 30 m hover. Flown twice at once: with `nfft run` and
//! `[on_uncontrollable] action = "parachute"`, and without it, where ArduCopter's own crash
//! check releases (crash_check.cpp: 30° of attitude error for 1 s). Asserted: with the bridge
//! the release comes within 0.3 s of the failure, and before the vehicle has lost the altitude
//! and tilt it lost without it. Both figures are printed. `nfft replay` of the bridge's own
//! link log makes the same call from the log alone.

mod sitl_support;

use sitl_support::bridge::{parachute_estimator, Bridge};
use sitl_support::flight::{fit_parachute, Vehicle};
use sitl_support::gcs::{AUTOPILOT, COMPANION};
use sitl_support::metrics::excursion;
use sitl_support::sitl::QUAD_X;

const HOVER_M: f64 = 30.0;
const MOTOR: u8 = 1;

struct Fall {
    /// Failure (the SIM_ENGINE_FAIL echo's lower bound) to the release text's upper bound, ms.
    release_ms: Option<u64>,
    /// Altitude above home at the onset and at the release (or the lowest seen), m.
    altitude_lost_m: f64,
    /// Largest tilt from before the onset to the release, deg.
    tilt_deg: f64,
    bridge_text_ms: Option<u64>,
    /// `nfft replay` of the bridge's link log: its uncontrollable call (motors, ms after the
    /// failure) with the action named.
    replayed: Option<(Vec<u64>, u64, String)>,
}

fn fly(label: &str, with_bridge: bool) -> Option<Fall> {
    let v = Vehicle::boot_frame(label, &QUAD_X)?;
    v.wait_scripts();
    let mut bridge = with_bridge.then(|| {
        let est = parachute_estimator(&v.sitl.dir);
        let b = Bridge::start_for_with(
            &v.sitl,
            "bridge",
            &v.sitl.companion_connect(),
            QUAD_X.vehicle,
            &est,
        );
        v.gcs.wait_for(20.0, "\"NFFT: bridge up\"", |t| {
            !t.texts_from(COMPANION, "NFFT: bridge up", 0).is_empty()
        });
        b
    });
    fit_parachute(&v.gcs);
    v.gcs.wait_gps(120.0);
    v.gcs.guided();
    v.gcs.arm_when_ready(120.0);
    let hold = v.gcs.takeoff(HOVER_M);
    v.gcs.fly_for(3.0);
    v.gcs.param_set("SIM_ENGINE_MUL", 0.0);
    let onset = v
        .gcs
        .param_set("SIM_ENGINE_FAIL", f32::from(1u8 << (MOTOR - 1)));
    v.gcs.fly_for(6.0);
    v.gcs.save(&v.sitl.dir);
    let t = v.gcs.truth();
    // AP_Parachute says "Parachute: Released"; SITL's parachute model "BANG! Parachute
    // deployed" when it sees the pin: the first of the two.
    let released = ["Parachute: Released", "BANG"]
        .iter()
        .filter_map(|text| {
            t.texts_from(AUTOPILOT, text, onset.after_ms)
                .into_iter()
                .next()
        })
        .min_by_key(|x| x.after_ms);
    let release_ms = released
        .as_ref()
        .map(|x| x.before_ms.unwrap_or(x.after_ms) - onset.after_ms);
    let end_ms = released
        .as_ref()
        .map_or(t.now_ms, |x| x.before_ms.unwrap_or(x.after_ms));
    let alt_at = |ms: u64| {
        t.altitude
            .iter()
            .rev()
            .find(|(at, _)| *at <= ms)
            .map_or(f64::NAN, |(_, a)| *a)
    };
    let lowest = t
        .altitude
        .iter()
        .filter(|(at, _)| *at >= onset.after_ms && *at <= end_ms)
        .fold(f64::INFINITY, |m, (_, a)| m.min(*a));
    let sp = sitl_support::gcs::Setpoint::Hold {
        ned: hold,
        yaw: 0.0,
    };
    let e = excursion(&t, &sp, onset.after_ms, end_ms);
    let bridge_text_ms = t
        .texts_from(COMPANION, "cannot fly it", onset.after_ms)
        .first()
        .map(|x| x.before_ms.unwrap_or(x.after_ms) - onset.after_ms);
    let replayed = bridge.as_mut().and_then(|b| {
        let r = b.replay(QUAD_X.vehicle, &parachute_estimator(&v.sitl.dir));
        let call = r["uncontrollable"].as_array()?.iter().find(|u| {
            u["time_boot_ms"]
                .as_u64()
                .is_some_and(|t| t >= onset.after_ms)
        })?;
        Some((
            call["motors"]
                .as_array()?
                .iter()
                .filter_map(|m| m.as_u64())
                .collect(),
            call["time_boot_ms"].as_u64()? - onset.after_ms,
            call["action"].as_str()?.to_string(),
        ))
    });
    Some(Fall {
        release_ms,
        altitude_lost_m: alt_at(onset.after_ms) - lowest,
        tilt_deg: e.abs_tilt_deg,
        bridge_text_ms,
        replayed,
    })
}

#[test]
fn the_bridge_releases_the_parachute_within_0_3_s_of_a_quad_motor_loss() {
    let with = std::thread::spawn(|| fly("chute-nfft", true));
    let without = std::thread::spawn(|| fly("chute-stock", false));
    let (with, without) = (with.join().unwrap(), without.join().unwrap());
    let (Some(with), Some(without)) = (with, without) else {
        return;
    };
    let ms = |v: Option<u64>| v.map_or("never".to_string(), |v| format!("{:.3}", v as f64 / 1e3));
    eprintln!(
        "| flight | release s after the failure | altitude lost before it m | tilt reached deg |"
    );
    eprintln!("|---|---|---|---|");
    for (name, f) in [("nfft", &with), ("ArduCopter alone", &without)] {
        eprintln!(
            "| {name} | {} | {:.2} | {:.0} |",
            ms(f.release_ms),
            f.altitude_lost_m,
            f.tilt_deg
        );
    }
    eprintln!(
        "bridge's STATUSTEXT {} s after the failure",
        ms(with.bridge_text_ms)
    );
    assert!(
        with.release_ms.is_some_and(|t| t <= 300),
        "released {} s after the failure",
        ms(with.release_ms)
    );
    assert!(with.bridge_text_ms.is_some(), "the bridge never said why");
    eprintln!("nfft replay of the bridge's log: {:?}", with.replayed);
    assert!(
        with.replayed
            .as_ref()
            .is_some_and(|(m, t, a)| m == &[u64::from(MOTOR)] && *t <= 300 && a == "parachute"),
        "nfft replay's uncontrollable call: {:?}",
        with.replayed
    );
    assert!(
        with.altitude_lost_m < without.altitude_lost_m && with.tilt_deg < without.tilt_deg,
        "nfft lost {:.2} m and tilted {:.0} deg; ArduCopter alone {:.2} m and {:.0} deg",
        with.altitude_lost_m,
        with.tilt_deg,
        without.altitude_lost_m,
        without.tilt_deg
    );
}
