//! `nfft replay` on real ArduCopter SITL flights (tests/data/sitl), against their sidecars.

use nfft::estimate::config::EstimatorConfig;
use nfft::model::Vehicle;
use nfft::run::events::EventKind;
use nfft::run::replay::{replay, ReplayOutcome};
use nfft::run::PipelineConfig;

fn run(name: &str, est: EstimatorConfig) -> (ReplayOutcome, serde_json::Value) {
    let vehicle = Vehicle::load("params/sitl-octa.toml").unwrap();
    let out = replay(
        format!("tests/data/sitl/{name}.tlog").as_ref(),
        &vehicle,
        est,
        PipelineConfig::default(),
    )
    .unwrap();
    let truth: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(format!("tests/data/sitl/{name}.json")).unwrap(),
    )
    .unwrap();
    (out, truth)
}

fn no_rpm() -> EstimatorConfig {
    let mut c = EstimatorConfig::default();
    c.rpm.enabled = false;
    c
}

fn check_failure_log(name: &str, est: EstimatorConfig, label: &str) {
    let (out, truth) = run(name, est);
    let f = &truth["failures"][0];
    let motor = f["motor"].as_u64().unwrap() as usize;
    let onset = f["onset_time_boot_ms"].as_u64().unwrap();
    let cleared = f["cleared_time_boot_ms"].as_u64().unwrap();
    let eff = f["effectiveness"].as_f64().unwrap();
    eprintln!("{name} [{label}]: {} events", out.events.len());
    let id = out
        .events
        .iter()
        .find(|e| e.motor == motor && e.kind == EventKind::Identified && e.time_boot_ms >= onset)
        .unwrap_or_else(|| panic!("{name} [{label}]: motor {motor} never identified"));
    let latency_s = (id.time_boot_ms - onset) as f64 / 1000.0;
    eprintln!("{name} [{label}]: motor {motor} identified {latency_s:.3} s after onset");
    // Before the restore no other motor may be named. After it, the returning motor's thrust
    // shakes the estimate of the motor opposite it (an open item: see docs/estimator.md);
    // those transients are printed, not hidden.
    let false_ids: Vec<_> = out
        .events
        .iter()
        .filter(|e| e.kind == EventKind::Identified && e.motor != motor && e.time_boot_ms < cleared)
        .collect();
    let after_restore: Vec<_> = out
        .events
        .iter()
        .filter(|e| {
            e.kind == EventKind::Identified && e.motor != motor && e.time_boot_ms >= cleared
        })
        .collect();
    eprintln!("{name} [{label}]: other motors named after the restore: {after_restore:?}");
    let settled: Vec<f64> = out
        .history
        .iter()
        .filter(|r| r.time_boot_ms >= onset + 2000 && r.time_boot_ms < cleared)
        .map(|r| r.eta_raw[motor - 1])
        .collect();
    let mean = settled.iter().sum::<f64>() / settled.len() as f64;
    eprintln!("{name} [{label}]: η̂ of motor {motor} from onset+2 s to clear: mean {mean:.3} (truth {eff})");
    let clear = out
        .events
        .iter()
        .find(|e| e.motor == motor && e.kind == EventKind::Cleared && e.time_boot_ms >= cleared);
    eprintln!(
        "{name} [{label}]: cleared {:?} s after restore",
        clear.map(|c| (c.time_boot_ms - cleared) as f64 / 1000.0)
    );
    assert!(
        latency_s <= 0.5,
        "{name} [{label}]: identified after {latency_s} s"
    );
    assert!(
        false_ids.is_empty(),
        "{name} [{label}]: false identifications {false_ids:?}"
    );
    assert!(
        clear.is_some(),
        "{name} [{label}]: motor {motor} not cleared after the restore"
    );
    assert!(
        clear.unwrap().time_boot_ms - cleared <= 2000,
        "{name} [{label}]: cleared only after {:?}",
        clear
    );
    // The sidecar's `effectiveness` is the thrust fraction SITL's physics really left,
    // measured from the log's own rpm through SITL's linear rpm law (tests/data/sitl/README.md).
    assert!(
        (mean - eff).abs() <= 0.1,
        "{name} [{label}]: η̂ {mean:.3} against {eff}"
    );
}

#[test]
fn hover_motor1_dead_is_identified_and_cleared() {
    check_failure_log("hover-m1-dead", EstimatorConfig::default(), "rpm");
    check_failure_log("hover-m1-dead", no_rpm(), "no rpm");
}

#[test]
fn forward_motor6_half_is_identified_estimated_and_cleared() {
    check_failure_log("fwd5-m6-half", EstimatorConfig::default(), "rpm");
    check_failure_log("fwd5-m6-half", no_rpm(), "no rpm");
}

#[test]
fn nominal_flights_identify_nothing() {
    for name in ["fwd8-nominal", "square8-nominal"] {
        for (est, label) in [(EstimatorConfig::default(), "rpm"), (no_rpm(), "no rpm")] {
            let (out, _) = run(name, est);
            let ids: Vec<_> = out
                .events
                .iter()
                .filter(|e| e.kind == EventKind::Identified)
                .collect();
            let min = out
                .history
                .iter()
                .filter(|r| r.armed)
                .map(|r| r.eta_raw.iter().take(8).cloned().fold(1.0, f64::min))
                .fold(1.0, f64::min);
            eprintln!(
                "{name} [{label}]: {} identifications; lowest η̂ while armed {min:.3}",
                ids.len()
            );
            assert!(
                ids.is_empty(),
                "{name} [{label}]: {:?}",
                &ids[..ids.len().min(6)]
            );
        }
    }
}

#[test]
fn replay_cli_prints_the_events_as_json_on_the_vehicle_clock() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args([
            "replay",
            "--tlog",
            "tests/data/sitl/hover-m1-dead.tlog",
            "--vehicle",
            "params/sitl-octa.toml",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let events = v["events"].as_array().unwrap();
    let first = &events[0];
    assert_eq!(first["motor"], 1);
    assert_eq!(first["kind"], "identified");
    assert!(first["time_boot_ms"].as_u64().unwrap() >= 62_476);
    assert!(first["effectiveness"].as_f64().unwrap() < 0.35);
    assert!(events
        .iter()
        .any(|e| e["motor"] == 1 && e["kind"] == "cleared"));
    // The per-failure summary, on the same clock.
    let failures = v["failures"].as_array().unwrap();
    assert_eq!(failures.len(), 1, "{failures:?}");
    let f = &failures[0];
    assert_eq!(f["motor"], 1);
    assert_eq!(f["onset_ms"], first["time_boot_ms"]);
    assert!(f["cleared_ms"].as_u64().unwrap() >= 72_486);
    assert!(f["settled_eta"].as_f64().unwrap() < 0.1);
    assert_eq!(f["cleared_while_failing"], false);
}

#[test]
fn replay_cli_no_rpm_ignores_the_esc_telemetry() {
    let run = |extra: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_nfft"))
            .args([
                "replay",
                "--tlog",
                "tests/data/sitl/hover-m8-80.tlog",
                "--vehicle",
                "params/sitl-octa.toml",
                "--json",
            ])
            .args(extra)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v["failures"][0]["identified_ms"].as_u64().unwrap()
    };
    // rpm shows motor 8's lost thrust at once; from the motion alone it takes the debiasing's
    // 0.25 s of evidence.
    let (with, without) = (run(&[]), run(&["--no-rpm"]));
    eprintln!("hover-m8-80 identified at {with} ms with rpm, {without} ms without");
    assert!(without > with + 150, "{with} {without}");
}
