//! `nfft demo --json` end to end at a speedup: the embedded vehicle, the bridge over loopback
//! MAVLink and the real Lua scripts.
//!
//! Asserted, as issue 7 states them: the JSON keys, the failed motor identified from the
//! aircraft's response alone (no rpm) within 0.5 s, the Lua script acking a new mixer, and
//! nfft's mean position error and peak yaw error each at most 0.6× the baseline's.

#[test]
fn demo_identifies_the_failed_motor_and_the_lua_script_applies_a_new_mixer() {
    let out_dir = std::env::temp_dir().join(format!("nfft-demo-test-{}", std::process::id()));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args(["demo", "--json", "--speedup", "8", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{v}");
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
