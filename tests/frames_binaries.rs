//! The real binaries on the hexa-X and the quad-X (issue #17): `nfft sim --vehicle` serving the
//! frame with its shipped .parm, `nfft run --vehicle` attached over UDP, and a pymavlink ground
//! station (tests/py/frame_gcs.py) that takes off, kills a motor and records what follows.
//! - hexa-X, motor 6: the bridge identifies it within 0.3 s (its own event, vehicle time), the
//!   script applies a failure mixer, and the vehicle holds altitude within 1.5 m;
//! - quad-X with CHUTE_ENABLED, motor 1, `[on_uncontrollable] action = "parachute"`: the
//!   autopilot's "Parachute: Released" within 0.3 s of the onset, and the bridge's call;
//! - the same quad with `nfft run --shadow`: the call is made and nothing is sent, so no
//!   release comes before ArduCopter's own crash check (a second of tumbling);
//! - the quad with `action = "land"`: called within 0.3 s, and the autopilot's next HEARTBEAT
//!   (1 Hz) says LAND.

mod pymavlink_support;
mod ready_support;

use std::process::Command;
use std::time::Duration;

use ready_support::Run as Nfft;

struct Flight {
    gcs: serde_json::Value,
    bridge: String,
}

/// One flight; `slot` keeps the tests' ports apart when they run at once.
fn fly(
    slot: u16,
    (vehicle, parm): (&str, &str),
    (motor, alt): (u8, f64),
    estimator: &str,
    extra: &[&str],
) -> Option<Flight> {
    let python = pymavlink_support::python()?;
    let port = 16000 + (std::process::id() % 1000) as u16 * 4 + slot;
    let addr = format!("127.0.0.1:{port}");
    let sim = Nfft::nfft(&[
        "sim",
        "--vehicle",
        vehicle,
        "--params",
        parm,
        "--speedup",
        "2",
        "--duration",
        "300",
        "--listen",
        &addr,
    ]);
    let est = std::env::temp_dir().join(format!(
        "nfft-frames-est-{}-{slot}.toml",
        std::process::id()
    ));
    std::fs::write(&est, estimator).unwrap();
    let connect = format!("udpout:{addr}");
    let est_arg = est.display().to_string();
    let mut args = vec![
        "--connect",
        &connect,
        "--vehicle",
        vehicle,
        "--estimator",
        &est_arg,
    ];
    args.extend_from_slice(extra);
    let bridge = Nfft::start(&args);
    assert!(
        bridge.wait_said("ready", Duration::from_secs(30)),
        "nfft run never got ready:\n{}\nnfft sim:\n{}",
        bridge.output(),
        sim.output()
    );
    let mut gcs = Command::new(&python);
    gcs.arg("-u")
        .arg(pymavlink_support::script("frame_gcs.py"))
        .arg(&addr)
        .arg(alt.to_string())
        .arg(motor.to_string())
        .arg("4");
    if estimator.contains("parachute") {
        gcs.arg("--chute");
    }
    let out = gcs.output().unwrap();
    let _ = std::fs::remove_file(&est);
    assert!(
        out.status.success(),
        "frame_gcs.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // A moment for the bridge's last lines.
    std::thread::sleep(Duration::from_millis(300));
    Some(Flight {
        gcs: v,
        bridge: bridge.output(),
    })
}

/// The first autopilot text containing `what` after the onset, ms after it.
fn text_after(r: &Flight, what: &str) -> Option<u64> {
    let onset = r.gcs["onset_ms"].as_u64().unwrap();
    r.gcs["texts"].as_array().unwrap().iter().find_map(|t| {
        let at = t[0].as_u64()?;
        (at >= onset && t[2].as_str()?.contains(what)).then(|| at - onset)
    })
}

/// `nfft run: {t} s motor {m} Identified (η̂ ..), confirmed at {c} s`: (motor, ms from the
/// onset to the confirmation, when the bridge acts).
fn bridge_identified(r: &Flight) -> Vec<(u8, i64)> {
    let onset = r.gcs["onset_ms"].as_i64().unwrap();
    r.bridge
        .split("nfft run:")
        .filter_map(|l| {
            let (_, rest) = l.trim_start().split_once(" s motor ")?;
            let mut it = rest.split_whitespace();
            let motor = it.next()?.parse().ok()?;
            (it.next()? == "Identified").then_some(())?;
            let (_, c) = rest.split_once("confirmed at ")?;
            let c = c.split_whitespace().next()?.parse::<f64>().ok()?;
            Some((motor, (c * 1000.0).round() as i64 - onset))
        })
        .collect()
}

const NO_RPM: &str = "[rpm]\nenabled = false\n";
const LAND: &str = "[rpm]\nenabled = false\n\n[on_uncontrollable]\naction = \"land\"\n";
const PARACHUTE: &str = "[rpm]\nenabled = false\n\n[on_uncontrollable]\naction = \"parachute\"\n";

#[test]
fn the_hexa_x_is_flown_on_by_nfft_sim_and_nfft_run() {
    let Some(r) = fly(
        0,
        ("params/hexa-x.toml", "params/sitl-hexa.parm"),
        (6, 10.0),
        NO_RPM,
        &[],
    ) else {
        return;
    };
    eprintln!("{}\n{}", r.gcs, r.bridge);
    assert_eq!(r.gcs["heartbeat_type"], 13, "MAV_TYPE_HEXAROTOR");
    assert_eq!(r.gcs["engine_fail_ack"], 32.0);
    let ids = bridge_identified(&r);
    assert!(
        ids.first()
            .is_some_and(|&(m, t)| m == 6 && (0..=300).contains(&t)),
        "identified {ids:?}"
    );
    assert!(ids.iter().all(|&(m, _)| m == 6), "identified {ids:?}");
    assert!(
        r.bridge.contains("the vehicle acked the failure mixer"),
        "{}",
        r.bridge
    );
    let onset = r.gcs["onset_ms"].as_u64().unwrap();
    let worst = r.gcs["altitude"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a[0].as_u64().unwrap() >= onset)
        .map(|a| (a[1].as_f64().unwrap() - 10.0).abs())
        .fold(0.0, f64::max);
    eprintln!("hexa-X: identified {ids:?} (motor, ms after onset), altitude within {worst:.2} m");
    assert!(
        worst <= 1.5,
        "altitude off by {worst:.2} m after the failure"
    );
}

#[test]
fn the_quad_x_parachute_goes_within_0_3_s_through_nfft_sim_and_nfft_run() {
    let Some(r) = fly(
        1,
        ("params/quad-x.toml", "params/sitl-quad.parm"),
        (1, 30.0),
        PARACHUTE,
        &[],
    ) else {
        return;
    };
    eprintln!("{}\n{}", r.gcs, r.bridge);
    assert_eq!(r.gcs["heartbeat_type"], 2, "MAV_TYPE_QUADROTOR");
    assert_eq!(r.gcs["chute_enabled"], 1.0);
    let released = text_after(&r, "Parachute: Released");
    eprintln!("quad-X: released {released:?} ms after the onset");
    assert!(
        released.is_some_and(|t| t <= 300),
        "released {released:?} ms after the onset"
    );
    assert!(
        r.bridge.contains("motor 1 lost, cannot fly it: parachute")
            && !r.bridge.contains("shadow: not sent"),
        "{}",
        r.bridge
    );
}

#[test]
fn the_quad_x_in_shadow_is_called_and_nothing_is_sent() {
    let Some(r) = fly(
        2,
        ("params/quad-x.toml", "params/sitl-quad.parm"),
        (1, 30.0),
        PARACHUTE,
        &["--shadow"],
    ) else {
        return;
    };
    eprintln!("{}\n{}", r.gcs, r.bridge);
    assert!(
        r.bridge
            .contains("motor 1 lost, cannot fly it: parachute (shadow: not sent)"),
        "{}",
        r.bridge
    );
    // Only ArduCopter's own crash check may release: 30° for a second's worth of loops.
    let released = text_after(&r, "Parachute: Released");
    eprintln!("quad-X in shadow: released {released:?} ms after the onset");
    assert!(
        released.is_none_or(|t| t >= 1000),
        "released {released:?} ms after the onset in shadow"
    );
    assert!(
        !r.bridge.contains("acked the failure mixer"),
        "{}",
        r.bridge
    );
}

#[test]
fn the_quad_x_is_called_and_switched_to_land_through_nfft_sim_and_nfft_run() {
    let Some(r) = fly(
        3,
        ("params/quad-x.toml", "params/sitl-quad.parm"),
        (1, 30.0),
        LAND,
        &[],
    ) else {
        return;
    };
    eprintln!("{}\n{}", r.gcs, r.bridge);
    const COPTER_LAND: u64 = 9;
    let onset = r.gcs["onset_ms"].as_i64().unwrap();
    // The call, on the vehicle's clock, as `nfft run` prints it; the command goes with it.
    let called = r.bridge.split("nfft run:").find_map(|l| {
        let (t, rest) = l.trim_start().split_once(" s motor ")?;
        if !rest.contains("cannot fly it: land") {
            return None;
        }
        Some((t.trim().parse::<f64>().ok()? * 1000.0).round() as i64 - onset)
    });
    // ArduCopter's HEARTBEAT, 1 Hz, is where a ground station sees the mode.
    let land = r.gcs["modes"].as_array().unwrap().iter().find_map(|m| {
        let at = m[0].as_i64()?;
        (m[1].as_u64()? == COPTER_LAND && at >= onset).then_some(at - onset)
    });
    eprintln!(
        "quad-X: called {called:?} ms, LAND in the next HEARTBEAT {land:?} ms after the onset"
    );
    assert!(
        called.is_some_and(|t| (0..=300).contains(&t)),
        "{}",
        r.bridge
    );
    assert!(
        land.is_some_and(|t| t <= called.unwrap_or(0) + 1100),
        "LAND {land:?} ms after the onset"
    );
    assert!(text_after(&r, "Parachute").is_none(), "{}", r.gcs);
}
