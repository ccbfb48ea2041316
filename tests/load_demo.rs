//! Issue 21 for `nfft demo --json`: run once as it is and once while busy threads load every
//! core. The baseline flight (the embedded vehicle alone, simulated time throughout) must give
//! identical figures. The nfft flight has a wall-clock part, the bridge against the simulator
//! at a speedup over loopback UDP, which moves its figures by a few tenths from run to run
//! even on an idle machine (docs/demo.md); under load it must still meet the demo's own
//! acceptance (tests/demo_flight.rs: motor 6 identified within 0.5 s, a new mixer acked within
//! 1 s, position error and peak yaw at most 0.6 × the baseline's).

mod load_support;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use load_support::{niced, BusyCores};

fn demo(out: &Path) -> (serde_json::Value, f64) {
    let started = Instant::now();
    let output = niced(env!("CARGO_BIN_EXE_nfft"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["demo", "--json", "--out"])
        .arg(out)
        .output()
        .expect("nfft demo starts");
    let wall_s = started.elapsed().as_secs_f64();
    assert!(
        output.status.success(),
        "nfft demo failed ({wall_s:.1} s): {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let v = serde_json::from_slice(&output.stdout).expect("one JSON object");
    (v, wall_s)
}

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("nfft-load-demo-{}-{name}", std::process::id()))
}

fn acceptance(v: &serde_json::Value, which: &str) {
    assert_eq!(v["identified_motor"], v["failed_motor"], "{which}: {v}");
    let iso = v["isolation_s"].as_f64().expect("isolated");
    assert!(iso <= 0.5, "{which}: isolation took {iso} s");
    let realloc = v["realloc_applied_s"]
        .as_f64()
        .expect("a new mixer was acked");
    assert!(
        realloc < 1.0,
        "{which}: mixer acked {realloc} s after onset"
    );
    let ratio = |f: &dyn Fn(&serde_json::Value) -> Option<f64>| {
        f(&v["nfft"]).unwrap() / f(&v["baseline"]).unwrap()
    };
    let pos = ratio(&|f| f["mean_position_error_m"].as_f64());
    let yaw = ratio(&|f| f["peak_error_deg"]["yaw"].as_f64());
    assert!(
        pos <= 0.6,
        "{which}: mean position error nfft/baseline = {pos:.2}"
    );
    assert!(yaw <= 0.6, "{which}: peak yaw nfft/baseline = {yaw:.2}");
}

#[test]
fn demo_baseline_is_identical_and_nfft_meets_its_bounds_with_every_core_busy() {
    let (unloaded, wall_unloaded) = demo(&temp("unloaded"));
    // Two busy threads a core, for at most 90 s whatever happens to the run.
    let busy = BusyCores::start(2, Duration::from_secs(90));
    let threads = busy.threads();
    let (loaded, wall_loaded) = demo(&temp("loaded"));
    let covered = busy.on();
    busy.stop();
    eprintln!(
        "unloaded {wall_unloaded:.1} s; loaded {wall_loaded:.1} s with {threads} busy threads{}",
        if covered {
            ""
        } else {
            "; the load ended before the run did"
        }
    );
    for key in [
        "identified_motor",
        "isolation_s",
        "realloc_applied_s",
        "nfft",
        "baseline",
    ] {
        eprintln!(
            "{key:>18}  unloaded {}\n{:>18}  loaded   {}",
            unloaded[key], "", loaded[key]
        );
    }
    assert_eq!(
        unloaded["baseline"], loaded["baseline"],
        "simulated time only: identical"
    );
    acceptance(&unloaded, "unloaded");
    acceptance(&loaded, "loaded");
    for dir in ["unloaded", "loaded"] {
        let _ = std::fs::remove_dir_all(temp(dir));
    }
}
