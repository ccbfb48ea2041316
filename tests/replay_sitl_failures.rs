//! Every real ArduCopter SITL flight in tests/data/sitl, replayed with and without ESC rpm,
//! against its sidecar's truth (issue 16's acceptance):
//! - each failed motor is identified within 0.5 s of the onset, and no other motor at any time
//!   (without rpm, a failure may instead be reported as ambiguous within 0.5 s between
//!   candidates that include the failed motors; they may be named later, once the data
//!   separates the explanations, or stay candidates to the clear);
//! - the settled raw η̂ (`nfft replay`'s per-failure summary) is within ±0.1 of the sidecar's
//!   `effectiveness`, the thrust fraction SITL's physics really left;
//! - a failed motor is never reported healthy before its failure is cleared, and is within 2 s
//!   after;
//! - nominal flights: nothing identified;
//! - and issue 20's: a complete failure (the sidecar's `effectiveness` below 0.05) is identified
//!   within 60 ms of its onset without rpm, as with it.

use nfft::estimate::config::EstimatorConfig;
use nfft::evaluate::detection::{grid_point, run_grid, GRID};
use nfft::model::Vehicle;
use nfft::run::events::EventKind;
use nfft::run::replay::{replay, ReplayOutcome};
use nfft::run::PipelineConfig;

struct Failure {
    motor: usize,
    effectiveness: f64,
    onset_ms: u64,
    cleared_ms: u64,
}

fn truth(name: &str) -> Vec<Failure> {
    let text = std::fs::read_to_string(format!("tests/data/sitl/{name}.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["failures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| Failure {
            motor: f["motor"].as_u64().unwrap() as usize,
            effectiveness: f["effectiveness"].as_f64().unwrap(),
            onset_ms: f["onset_time_boot_ms"].as_u64().unwrap(),
            cleared_ms: f["cleared_time_boot_ms"].as_u64().unwrap(),
        })
        .collect()
}

fn replay_log(name: &str, rpm: bool) -> ReplayOutcome {
    let vehicle = Vehicle::load("params/sitl-octa.toml").unwrap();
    let mut est = EstimatorConfig::default();
    est.rpm.enabled = rpm;
    replay(
        format!("tests/data/sitl/{name}.tlog").as_ref(),
        &vehicle,
        est,
        PipelineConfig::default(),
    )
    .unwrap()
}

fn check(name: &str, rpm: bool) {
    let label = if rpm { "rpm" } else { "no rpm" };
    let truth = truth(name);
    let out = replay_log(name, rpm);
    for f in &out.failures {
        eprintln!("{name} [{label}]: {f:?}");
    }
    for a in &out.ambiguities {
        eprintln!("{name} [{label}]: {a:?}");
    }
    let onset0 = truth.iter().map(|f| f.onset_ms).min();
    let first_alarm = out
        .alarms
        .iter()
        .find(|a| onset0.is_none_or(|t| a.to_ms >= t));
    eprintln!(
        "{name} [{label}]: {} alarms; the first from the onset {:?} ms after it",
        out.alarms.len(),
        first_alarm.map(|a| a.from_ms as i64 - onset0.unwrap_or(0) as i64)
    );
    // The detection stage's delay and false alarms over its grid on this log (docs/estimator.md
    // §9): healthy flight is the armed flight before the onset.
    let mut updates = Vec::new();
    for r in out.history.iter().filter(|r| r.armed) {
        let t_us = r.time_boot_ms * 1000;
        let dt = updates.last().map_or(0.0, |&(t, _, _): &(u64, f64, _)| {
            t_us.saturating_sub(t) as f64 * 1e-6
        });
        updates.push((t_us, dt, r.innovation));
    }
    // At the shipped setting: no alarm in healthy flight (the forward flights' pitch-over into
    // their 8 m/s leg reads 17 σ on the pitch row for 20 ms, docs/estimator.md §9), and every
    // failure seen within 50 ms.
    let early: Vec<_> = out
        .alarms
        .iter()
        .filter(|a| onset0.is_none_or(|t| a.from_ms < t))
        .collect();
    assert!(
        early.is_empty(),
        "{name} [{label}]: alarms in healthy flight {early:?}"
    );
    if let Some(t) = onset0 {
        let seen = first_alarm.is_some_and(|a| a.from_ms <= t + 50);
        assert!(
            seen,
            "{name} [{label}]: no alarm within 50 ms: {:?}",
            out.alarms
        );
    }
    let onset_us = onset0.map(|t| t * 1000);
    let (delay, false_alarms) = run_grid(&updates, 0..onset_us.unwrap_or(u64::MAX), onset_us);
    let grid: Vec<_> = (0..GRID)
        .map(|k| {
            (
                grid_point(k),
                delay[k].map(|d| (d * 1e3).round()),
                false_alarms[k],
            )
        })
        .collect();
    eprintln!("{name} [{label}]: detection grid ((nu, h), delay ms, false alarms): {grid:?}");
    let failed: Vec<usize> = truth.iter().map(|f| f.motor).collect();
    let wrong: Vec<_> = out
        .events
        .iter()
        .filter(|e| e.kind == EventKind::Identified && !failed.contains(&e.motor))
        .collect();
    assert!(
        wrong.is_empty(),
        "{name} [{label}]: wrong motors identified {wrong:?}"
    );
    if truth.is_empty() {
        assert!(out.events.is_empty(), "{name} [{label}]: {:?}", out.events);
        return;
    }
    let onset = truth.iter().map(|f| f.onset_ms).min().unwrap();
    let identified_in_time = truth.iter().all(|f| {
        out.failures
            .iter()
            .any(|s| s.motor == f.motor && s.identified_ms <= f.onset_ms + 500)
    });
    // Without rpm the estimator may say it cannot tell instead: then it must say so in time and
    // name every failed motor among its candidates. It may name them later, once the data tells
    // the explanations apart (the excitation's job in flight), and no wrong motor ever (above).
    let said_ambiguous = out
        .ambiguities
        .iter()
        .find(|a| a.from_ms <= onset + 500 && failed.iter().all(|m| a.candidates.contains(m)));
    if !identified_in_time {
        assert!(
            !rpm && said_ambiguous.is_some(),
            "{name} [{label}]: neither identified within 0.5 s nor reported ambiguous: {:?} {:?}",
            out.failures,
            out.ambiguities
        );
        eprintln!("{name} [{label}]: ambiguous {said_ambiguous:?}");
    }
    for f in &truth {
        let Some(s) = out.failures.iter().find(|s| s.motor == f.motor) else {
            // Never named: only if it stayed among an ambiguity's candidates to its clear.
            let held = out.ambiguities.iter().any(|a| {
                a.candidates.contains(&f.motor)
                    && a.from_ms <= f.onset_ms + 500
                    && a.to_ms + 500 >= f.cleared_ms
            });
            assert!(
                !rpm && held,
                "{name} [{label}]: motor {} never identified",
                f.motor
            );
            continue;
        };
        if !identified_in_time {
            assert!(
                said_ambiguous.is_some_and(|a| a.from_ms <= s.onset_ms),
                "{name} [{label}]: motor {} identified late without an ambiguity first",
                f.motor
            );
        }
        let latency_s = (s.identified_ms as f64 - f.onset_ms as f64) / 1000.0;
        let settled = s.settled_eta.unwrap();
        let clear_s = s
            .cleared_ms
            .map(|c| (c as f64 - f.cleared_ms as f64) / 1000.0);
        eprintln!(
            "{name} [{label}]: motor {} identified {latency_s:.3} s after onset, settled η̂ \
             {settled:.3} (truth {}), healthy {clear_s:?} s after the clear",
            f.motor, f.effectiveness
        );
        assert!(
            latency_s >= 0.0 && (latency_s <= 0.5 || !identified_in_time),
            "{name} [{label}]: motor {} identified {latency_s} s after onset",
            f.motor
        );
        if f.effectiveness < 0.05 {
            assert!(
                latency_s <= 0.060,
                "{name} [{label}]: complete failure of motor {} identified {latency_s} s after onset",
                f.motor
            );
        }
        assert!(
            (settled - f.effectiveness).abs() <= 0.1,
            "{name} [{label}]: motor {} settled at {settled:.3}, truth {}",
            f.motor,
            f.effectiveness
        );
        // One failure from identification to clear: never reported healthy in between.
        assert!(
            !s.cleared_while_failing,
            "{name} [{label}]: motor {} reported healthy while failing",
            f.motor
        );
        let early: Vec<_> = out
            .events
            .iter()
            .filter(|e| {
                e.motor == f.motor && e.kind == EventKind::Cleared && e.time_boot_ms < f.cleared_ms
            })
            .collect();
        assert!(
            early.is_empty(),
            "{name} [{label}]: cleared early {early:?}"
        );
        let clear_s = clear_s.unwrap_or_else(|| {
            panic!("{name} [{label}]: motor {} never reported healthy", f.motor)
        });
        assert!(
            clear_s <= 2.0,
            "{name} [{label}]: motor {} healthy only {clear_s} s after the clear",
            f.motor
        );
        assert_eq!(
            out.failures.iter().filter(|s| s.motor == f.motor).count(),
            1,
            "{name} [{label}]: motor {} identified again",
            f.motor
        );
    }
}

macro_rules! logs {
    ($($test:ident: $name:literal, $rpm:expr;)*) => {$(
        #[test]
        fn $test() {
            check($name, $rpm);
        }
    )*};
}

logs! {
    hover_m1_dead_rpm: "hover-m1-dead", true;
    hover_m1_dead_no_rpm: "hover-m1-dead", false;
    fwd5_m6_half_rpm: "fwd5-m6-half", true;
    fwd5_m6_half_no_rpm: "fwd5-m6-half", false;
    hover_m4m7_half_rpm: "hover-m4m7-half", true;
    hover_m4m7_half_no_rpm: "hover-m4m7-half", false;
    fwd5_m1m6_70_rpm: "fwd5-m1m6-70", true;
    fwd5_m1m6_70_no_rpm: "fwd5-m1m6-70", false;
    hover_m8_80_rpm: "hover-m8-80", true;
    hover_m8_80_no_rpm: "hover-m8-80", false;
    fwd8_nominal_rpm: "fwd8-nominal", true;
    fwd8_nominal_no_rpm: "fwd8-nominal", false;
    square8_nominal_rpm: "square8-nominal", true;
    square8_nominal_no_rpm: "square8-nominal", false;
}

/// Every log in tests/data/sitl has a test above, with and without rpm: a log added later is
/// not silently skipped.
#[test]
fn every_log_is_checked() {
    let this = std::fs::read_to_string("tests/replay_sitl_failures.rs").unwrap();
    for entry in std::fs::read_dir("tests/data/sitl").unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "tlog") {
            let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
            for rpm in [true, false] {
                assert!(
                    this.contains(&format!("\"{stem}\", {rpm};")),
                    "{stem} has no test with rpm {rpm}"
                );
            }
        }
    }
}
