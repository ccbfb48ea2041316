//! `nfft bench --json` keeps the key names the issues give, each with a finite figure. Speed
//! targets are read from its output, not asserted here.

#[test]
fn bench_json_has_every_hot_path() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args(["bench", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "allocation_solve_us",
        "estimator_update_us",
        "estimator_update_ambiguous_us",
        "channel_encode_us",
        "pipeline_latency_us",
    ] {
        for stat in ["median", "p99"] {
            let x = v[key][stat]
                .as_f64()
                .unwrap_or_else(|| panic!("{key}.{stat} missing in {v}"));
            assert!(x.is_finite() && x > 0.0, "{key}.{stat} = {x}");
        }
    }
    for key in ["sim_realtime_factor", "rss_mib"] {
        let x = v[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} missing in {v}"));
        assert!(x.is_finite() && x > 0.0, "{key} = {x}");
    }
    assert!(
        v["pipeline_mixers"].as_f64().unwrap() >= 1.0,
        "the timed pipeline never allocated: {v}"
    );
}
