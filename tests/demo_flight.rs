//! `nfft demo --json` end to end at a speedup: the embedded vehicle, the bridge over loopback
//! MAVLink and the real Lua scripts.
//!
//! Asserted, as issue 7 states them: the JSON keys, the failed motor identified from the
//! aircraft's response alone (no rpm) within 0.5 s, the Lua script acking a new mixer, and
//! nfft's mean position error and peak yaw error each at most 0.6× the baseline's.

/// `nfft demo --json --speedup 8` with `extra` arguments, its files in `out_dir`.
fn demo_json(extra: &[&str], out_dir: &std::path::Path) -> serde_json::Value {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args(["demo", "--json", "--speedup", "8"])
        .args(extra)
        .arg("--out")
        .arg(out_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{v}");
    v
}

#[test]
fn demo_identifies_the_failed_motor_and_the_lua_script_applies_a_new_mixer() {
    let out_dir = std::env::temp_dir().join(format!("nfft-demo-test-{}", std::process::id()));
    let v = demo_json(&[], &out_dir);
    assert_eq!(v["failed_motor"], 6);
    // The evaluation's outdoor day (docs/demo.md): both flights in wind.
    let wind = &v["wind_ned_mps"];
    let w = (0..2)
        .map(|i| wind[i].as_f64().unwrap().powi(2))
        .sum::<f64>();
    assert!(
        w.sqrt() > 1.0 && v["gusts_mps"].as_f64().unwrap() > 0.0,
        "{wind}"
    );
    assert_eq!(v["identified_motor"], v["failed_motor"]);
    let iso = v["isolation_s"].as_f64().expect("isolated");
    assert!(iso <= 0.5, "isolation took {iso} s");
    let realloc = v["realloc_applied_s"]
        .as_f64()
        .expect("a new mixer was acked");
    assert!(
        realloc >= iso - 0.1 && realloc < 1.0,
        "mixer acked {realloc} s after onset"
    );
    for flight in ["nfft", "baseline"] {
        for axis in ["roll", "pitch", "yaw"] {
            assert!(
                v[flight]["peak_error_deg"][axis]
                    .as_f64()
                    .unwrap()
                    .is_finite(),
                "{flight} {axis}"
            );
        }
        assert!(v[flight]["mean_position_error_m"].as_f64().unwrap() > 0.0);
    }
    let ratio = |key: &dyn Fn(&serde_json::Value) -> f64| key(&v["nfft"]) / key(&v["baseline"]);
    let pos = ratio(&|f| f["mean_position_error_m"].as_f64().unwrap());
    let yaw = ratio(&|f| f["peak_error_deg"]["yaw"].as_f64().unwrap());
    assert!(pos <= 0.6, "mean position error nfft/baseline = {pos:.2}");
    assert!(yaw <= 0.6, "peak yaw error nfft/baseline = {yaw:.2}");
    assert!(out_dir.join("nfft_truth.csv").exists() && out_dir.join("baseline_truth.csv").exists());
    // The Fig. 5 and Fig. 6 analogues, and the bridge's estimate log with the failure mixer in it.
    for png in [
        "fig5_eta.png",
        "fig5_allocation.png",
        "fig5_residual_force.png",
        "fig6_attitude_error.png",
    ] {
        let bytes = std::fs::read(out_dir.join(png)).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 50_000,
            "{png}"
        );
    }
    let log = std::fs::read_to_string(out_dir.join("nfft_estimates.csv")).unwrap();
    assert_eq!(
        log.lines().next(),
        Some(nfft::run::estimate_log::csv_header(8).as_str())
    );
    assert!(log.lines().count() > 1000);
    assert!(log
        .lines()
        .any(|l| l.contains(",applied,") || l.contains(",dropped_")));
    let _ = std::fs::remove_dir_all(&out_dir);
}

/// Issue #17: the hexa-X flies the same lap with its motor 6 (rear-left) dead. The failure
/// leaves it yaw in one direction only, so yaw may drift; roll, pitch and position may not.
#[test]
fn the_hexa_demo_identifies_motor_6_and_holds_roll_pitch_and_position() {
    let out_dir = std::env::temp_dir().join(format!("nfft-demo-hexa-{}", std::process::id()));
    let v = demo_json(&["--vehicle", "params/hexa-x.toml"], &out_dir);
    assert_eq!(v["frame"], "hexa X");
    assert_eq!(v["failed_motor"], 6);
    assert_eq!(v["identified_motor"], 6);
    let iso = v["isolation_s"].as_f64().expect("isolated");
    assert!(iso <= 0.3, "isolation took {iso} s");
    assert!(
        v["realloc_applied_s"]
            .as_f64()
            .expect("a new mixer was acked")
            < 1.0
    );
    let get = |flight: &str, path: &[&str]| {
        path.iter()
            .fold(&v[flight], |x, k| &x[*k])
            .as_f64()
            .unwrap()
    };
    for axis in ["roll", "pitch"] {
        let r = get("nfft", &["peak_error_deg", axis]) / get("baseline", &["peak_error_deg", axis]);
        assert!(r <= 0.8, "peak {axis} error nfft/baseline = {r:.2}");
    }
    let pos = get("nfft", &["mean_position_error_m"]) / get("baseline", &["mean_position_error_m"]);
    assert!(pos <= 0.6, "mean position error nfft/baseline = {pos:.2}");
    let log = std::fs::read_to_string(out_dir.join("nfft_estimates.csv")).unwrap();
    assert_eq!(
        log.lines().next(),
        Some(nfft::run::estimate_log::csv_header(6).as_str())
    );
    // The failure table gives yaw up as a two-sided axis and keeps it at the lowest priority.
    assert!(
        log.lines().any(|l| l.contains(",dropped_yaw,")),
        "no failure table"
    );
    let _ = std::fs::remove_dir_all(&out_dir);
}

/// The quad-X cannot fly on three rotors: its demo is the parachute lap, 30 m up, the
/// parachute released by the bridge (`[on_uncontrollable] action = "parachute"`) against
/// ArduCopter's own crash check in the flight without it.
#[test]
fn the_quad_demo_releases_the_parachute_long_before_arducopters_crash_check() {
    let out_dir = std::env::temp_dir().join(format!("nfft-demo-quad-{}", std::process::id()));
    let v = demo_json(&["--vehicle", "params/quad-x.toml"], &out_dir);
    let _ = std::fs::remove_dir_all(&out_dir);
    assert_eq!(v["scenario"], "parachute lap");
    assert_eq!(v["on_uncontrollable"], "parachute");
    assert_eq!(v["failed_motor"], 1);
    assert_eq!(v["identified_motor"], 1);
    let called = v["uncontrollable_s"].as_f64().unwrap();
    let (n, b) = (&v["fall"]["nfft"], &v["fall"]["baseline"]);
    let f = |x: &serde_json::Value, k: &str| x[k].as_f64().unwrap();
    let released = f(n, "release_s");
    assert!(called <= released && released <= 0.3, "{n}");
    // crash_check.cpp: a second of 30° attitude error before its release, if it comes at all.
    assert!(b["release_s"].as_f64().is_none_or(|t| t >= 1.0), "{b}");
    assert!(f(n, "altitude_lost_m") < 0.5, "{n}");
    assert!(f(n, "altitude_lost_m") < f(b, "altitude_lost_m"), "{n} {b}");
    assert!(f(n, "tilt_deg") < f(b, "tilt_deg"), "{n} {b}");
    // Under the canopy to the ground.
    assert!(f(n, "impact_mps") < 7.0, "{n}");
}

/// `--shadow` on the quad: the bridge still calls the loss uncontrollable, and sends nothing:
/// the only release is ArduCopter's own crash check, a second or more after the loss.
#[test]
fn the_quad_demo_in_shadow_calls_the_loss_and_releases_nothing() {
    let out_dir =
        std::env::temp_dir().join(format!("nfft-demo-quad-shadow-{}", std::process::id()));
    let v = demo_json(
        &[
            "--vehicle",
            "params/quad-x.toml",
            "--shadow",
            "--no-baseline",
        ],
        &out_dir,
    );
    let _ = std::fs::remove_dir_all(&out_dir);
    assert_eq!(v["shadow"], true);
    assert!(
        v["uncontrollable_s"].as_f64().is_some_and(|t| t <= 0.3),
        "{v}"
    );
    let n = &v["fall"]["nfft"];
    assert!(n["release_s"].as_f64().is_none_or(|t| t >= 1.0), "{n}");
    assert!(v["realloc_applied_s"].is_null(), "{v}");
}
