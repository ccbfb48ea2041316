//! Issue 21: a loaded machine never changes a published figure. `nfft evaluate --quick --json`
//! is run once as it is and once while busy threads load every core; every simulated-time
//! figure (the JSON and the CSV files) must be identical, byte for byte. Only wall time may
//! differ, so nothing here is timed: the assertion is equality.

mod load_support;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use load_support::{niced, BusyCores};

struct Run {
    json: String,
    csv: BTreeMap<String, Vec<u8>>,
    wall_s: f64,
}

fn quick_evaluation(out: &Path) -> Run {
    let started = Instant::now();
    let output = niced(env!("CARGO_BIN_EXE_nfft"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["evaluate", "--quick", "--json", "--out"])
        .arg(out)
        .output()
        .expect("nfft evaluate starts");
    let wall_s = started.elapsed().as_secs_f64();
    assert!(
        output.status.success(),
        "nfft evaluate --quick failed ({:.1} s): {}",
        wall_s,
        String::from_utf8_lossy(&output.stderr)
    );
    let mut csv = BTreeMap::new();
    for entry in std::fs::read_dir(out).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "csv") {
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            csv.insert(name, std::fs::read(&path).unwrap());
        }
    }
    Run {
        json: String::from_utf8(output.stdout).unwrap(),
        csv,
        wall_s,
    }
}

/// Every number of the JSON with its path, in order, for the side-by-side print.
fn leaves(v: &serde_json::Value, path: String, out: &mut Vec<(String, String)>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, v) in m {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                leaves(v, p, out);
            }
        }
        serde_json::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                leaves(v, format!("{path}[{i}]"), out);
            }
        }
        other => out.push((path, other.to_string())),
    }
}

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("nfft-load-evaluate-{}-{name}", std::process::id()))
}

#[test]
fn quick_evaluation_figures_are_identical_with_every_core_busy() {
    let unloaded = quick_evaluation(&temp("unloaded"));
    // Four busy threads a core, for at most a minute whatever happens to the run.
    let busy = BusyCores::start(4, Duration::from_secs(60));
    let threads = busy.threads();
    let loaded = quick_evaluation(&temp("loaded"));
    let covered = busy.on();
    let rounds = busy.stop();
    eprintln!(
        "unloaded {:.1} s; loaded {:.1} s with {threads} busy threads ({rounds} spin rounds){}",
        unloaded.wall_s,
        loaded.wall_s,
        if covered {
            ""
        } else {
            "; the load ended before the run did"
        }
    );

    let parse =
        |s: &str| -> serde_json::Value { serde_json::from_str(s).expect("one JSON object") };
    let (a, b) = (parse(&unloaded.json), parse(&loaded.json));
    let (mut la, mut lb) = (Vec::new(), Vec::new());
    leaves(&a, String::new(), &mut la);
    leaves(&b, String::new(), &mut lb);
    eprintln!("{:<70} {:>22} {:>22}", "figure", "unloaded", "loaded");
    for ((path, x), (_, y)) in la.iter().zip(&lb) {
        eprintln!(
            "{path:<70} {x:>22} {y:>22}{}",
            if x == y { "" } else { "  <- differs" }
        );
    }
    assert_eq!(a, b, "the quick evaluation's JSON changed under load");
    assert_eq!(unloaded.json, loaded.json, "same values, different text");
    assert!(!unloaded.csv.is_empty());
    assert_eq!(
        unloaded.csv.keys().collect::<Vec<_>>(),
        loaded.csv.keys().collect::<Vec<_>>()
    );
    for (name, bytes) in &unloaded.csv {
        assert!(loaded.csv[name] == *bytes, "{name} changed under load");
    }
    for dir in ["unloaded", "loaded"] {
        let _ = std::fs::remove_dir_all(temp(dir));
    }
}
