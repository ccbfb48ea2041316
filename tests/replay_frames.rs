//! `nfft replay` on real ArduCopter SITL logs of the hexa-X and the quad-X (issue #17): the
//! bridge's own link logs from tests/sitl_frames.rs and tests/sitl_parachute.rs, trimmed
//! (tests/data/sitl-frames/README.md). Each is replayed without rpm, with the vehicle file the
//! bridge flew and, for the quad, `[on_uncontrollable] action = "parachute"`. Asserted against
//! the sidecar's truth (the SIM_ENGINE_FAIL echo): the failed motor confirmed within 0.3 s, no
//! other motor ever; the hexa's failure flown (no uncontrollable call), the quad's called
//! uncontrollable within 0.3 s with the parachute named. And one nominal log from
//! tests/sitl_quad_nominal.rs, in which nothing may be named.

use nfft::estimate::config::EstimatorConfig;
use nfft::model::Vehicle;
use nfft::run::events::{EventDetector, EventKind, DEFAULT_CONFIRM_MS};
use nfft::run::replay::{replay, ReplayOutcome};
use nfft::run::uncontrollable::UncontrollableAction;
use nfft::run::PipelineConfig;

struct Truth {
    vehicle: String,
    motor: usize,
    onset_ms: u64,
}

fn truth(name: &str) -> Truth {
    let path = format!("tests/data/sitl-frames/{name}.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let f = &v["failures"][0];
    Truth {
        vehicle: v["vehicle"].as_str().unwrap().to_string(),
        motor: f["motor"].as_u64().unwrap() as usize,
        onset_ms: f["onset_time_boot_ms"].as_u64().unwrap(),
    }
}

/// `name` replayed without rpm for the vehicle file `vehicle`, as the bridge flew it.
fn replay_log(name: &str, vehicle: &str, parachute: bool) -> ReplayOutcome {
    let vehicle = Vehicle::load(vehicle).unwrap();
    let mut est = EstimatorConfig::default();
    est.rpm.enabled = false;
    if parachute {
        est.on_uncontrollable.action = UncontrollableAction::Parachute;
    }
    replay(
        format!("tests/data/sitl-frames/{name}.tlog").as_ref(),
        &vehicle,
        est,
        PipelineConfig::default(),
    )
    .unwrap()
}

/// The confirmation of the failed motor after the onset, ms; panics on any other motor.
fn confirmed_after_onset(name: &str, t: &Truth, out: &ReplayOutcome) -> u64 {
    let identified: Vec<_> = out
        .events
        .iter()
        .filter(|e| e.kind == EventKind::Identified)
        .collect();
    eprintln!("{name}: {identified:?} {:?}", out.uncontrollable);
    assert!(
        identified.iter().all(|e| e.motor == t.motor),
        "{name}: identified {identified:?}, motor {} failed",
        t.motor
    );
    let first = identified
        .iter()
        .find(|e| e.confirmed_ms >= t.onset_ms)
        .unwrap_or_else(|| panic!("{name}: motor {} never identified", t.motor));
    first.confirmed_ms - t.onset_ms
}

#[test]
fn hexa_failures_on_sitl_are_found_in_the_replay_and_flown() {
    for name in ["hexa-hover-m1-dead", "hexa-fwd5-m4-dead"] {
        let t = truth(name);
        let out = replay_log(name, &t.vehicle, true);
        let ms = confirmed_after_onset(name, &t, &out);
        eprintln!(
            "{name}: motor {} confirmed {ms} ms after the onset",
            t.motor
        );
        assert!(ms <= 300, "{name}: confirmed {ms} ms after the onset");
        assert!(
            out.uncontrollable.is_empty(),
            "{name}: a hexa-X single failure called uncontrollable: {:?}",
            out.uncontrollable
        );
        assert!(out.mixer_updates > 0, "{name}: no mixer computed");
    }
}

#[test]
fn the_quad_motor_loss_on_sitl_is_called_uncontrollable_in_the_replay() {
    let name = "quad-hover-m1-dead";
    let t = truth(name);
    let out = replay_log(name, &t.vehicle, true);
    let ms = confirmed_after_onset(name, &t, &out);
    let call = out
        .uncontrollable
        .iter()
        .find(|u| u.time_boot_ms >= t.onset_ms)
        .unwrap_or_else(|| panic!("{name}: never called uncontrollable"));
    let call_ms = call.time_boot_ms - t.onset_ms;
    eprintln!("{name}: confirmed {ms} ms, called uncontrollable {call_ms} ms after the onset");
    assert!(ms <= 300 && call_ms <= 300, "{name}: {ms} / {call_ms} ms");
    assert_eq!(call.motors, vec![t.motor]);
    assert_eq!(call.action, "parachute");
    // Reported once per failure.
    assert_eq!(out.uncontrollable.len(), 1, "{:?}", out.uncontrollable);
    // The action is the configuration's: with the default it is named "none".
    let quiet = replay_log(name, &t.vehicle, false);
    assert_eq!(quiet.uncontrollable.len(), 1);
    assert_eq!(quiet.uncontrollable[0].action, "none");
}

/// Ten minutes of nominal gusty flight on SITL's quad-X, trimmed to the turn in which the
/// bridge once named motors 1 and 2 (tests/sitl_quad_nominal.rs failed CI so): a thrust
/// shortfall with the yaw swinging, which losing two opposite rotors of the same spin explains
/// without any roll or pitch. Asserted: the replay names nothing and calls nothing; and the log
/// still holds what named them, so that this test can fail: the same estimates through a
/// detector without the balanced-pattern hold confirm motors 1 and 2.
#[test]
fn a_gusty_turn_on_the_sitl_quad_names_no_motor_in_the_replay() {
    let name = "quad-gusty-turn-nominal";
    let vehicle = "params/sitl-quad.toml";
    let out = replay_log(name, vehicle, true);
    let eff = EstimatorConfig::default().effectiveness;
    let b0 = Vehicle::load(vehicle).unwrap().b0();
    // The bridge's own detector with the balanced-pattern hold turned off.
    let mut unbalanced =
        EventDetector::as_bridge_runs_it(eff.zeta, eff.xi, DEFAULT_CONFIRM_MS, &b0)
            .with_balanced_hold(&[], 0);
    let mut without_hold = Vec::new();
    for row in out.history.iter().filter(|r| r.armed) {
        if row.ambiguous {
            unbalanced.forget_pending();
        } else {
            unbalanced.observe(row.time_boot_ms, &row.eta_raw[..4], &mut without_hold);
        }
    }
    let lowest = out
        .history
        .iter()
        .map(|r| r.eta_raw[..4].iter().copied().fold(1.0, f64::min))
        .fold(1.0, f64::min);
    eprintln!(
        "{name}: {} estimates, lowest raw η̂ {lowest:.2}; events {:?}; without the balanced hold {without_hold:?}",
        out.history.len(),
        out.events
    );
    assert!(
        out.history.len() > 2000,
        "only {} estimates",
        out.history.len()
    );
    assert!(out.events.is_empty(), "{name}: events {:?}", out.events);
    assert!(out.uncontrollable.is_empty(), "{:?}", out.uncontrollable);
    let named: Vec<_> = without_hold
        .iter()
        .filter(|e| e.kind == EventKind::Identified)
        .map(|e| e.motor)
        .collect();
    assert_eq!(named, vec![1, 2], "without the hold: {without_hold:?}");
}
