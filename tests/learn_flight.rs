//! Issue #9: with the shipped trained φ (params/phi-octocopter-h6.safetensors, made by the
//! commands in docs/learn.md §5), the demo's and the evaluation's position error is lower than
//! with the analytic drag basis. Both flown in process and in simulated time through the
//! bridge's own pipeline (`evaluate::fly`), the same estimator tuning for both bases: the
//! shipped params/estimator.toml, only `weights_file` differs.

use std::path::Path;

use nfft::demo::in_process::flight_spec;
use nfft::demo::scenario::ScenarioConfig;
use nfft::evaluate::paper::{FailureSet, PaperScenario};
use nfft::evaluate::{fly, Controller, EvalSetup, FlightRecord, FlightSpec};

const PHI: &str = "params/phi-octocopter-h6.safetensors";

fn setups() -> (EvalSetup, EvalSetup) {
    let drag = EvalSetup::shipped().unwrap();
    assert!(
        drag.estimator.neural_fly.weights_file.is_empty(),
        "the shipped tuning uses the analytic basis"
    );
    let mut phi = drag.clone();
    phi.estimator.neural_fly.weights_file = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(PHI)
        .to_string_lossy()
        .into_owned();
    (drag, phi)
}

/// ‖p − p_d‖ over the route: (mean, peak) over the whole route and over the failure windows.
#[derive(Clone, Copy, Debug)]
struct PositionError {
    mean_m: f64,
    peak_m: f64,
    failure_mean_m: f64,
    failure_peak_m: f64,
}

fn position_error(rec: &FlightRecord) -> PositionError {
    let windows = rec.failure_windows();
    let (mut all, mut fail) = (Vec::new(), Vec::new());
    for r in rec.truth.iter().filter(|r| r.phase_rectangle) {
        let e = (r.position_ned_m - r.position_target_ned_m).norm();
        all.push(e);
        if windows
            .iter()
            .any(|&(on, off, _)| r.time_us >= on && r.time_us < off)
        {
            fail.push(e);
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let peak = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    assert!(!all.is_empty() && !fail.is_empty());
    PositionError {
        mean_m: mean(&all),
        peak_m: peak(&all),
        failure_mean_m: mean(&fail),
        failure_peak_m: peak(&fail),
    }
}

fn fly_both(
    drag: &EvalSetup,
    phi: &EvalSetup,
    spec: &FlightSpec,
) -> (PositionError, PositionError) {
    let d = fly(drag, spec).unwrap();
    let p = fly(phi, spec).unwrap();
    // The trained φ really flew: its estimate differs from the analytic basis's.
    assert_ne!(
        d.bridge.last().map(|r| r.residual_force_ned_n),
        p.bridge.last().map(|r| r.residual_force_ned_n)
    );
    (position_error(&d), position_error(&p))
}

fn print(what: &str, d: &PositionError, p: &PositionError) {
    eprintln!(
        "{what}: analytic mean {:.3} m peak {:.3} m (failure window mean {:.3} peak {:.3}) | \
         trained φ mean {:.3} m peak {:.3} m (failure window mean {:.3} peak {:.3})",
        d.mean_m,
        d.peak_m,
        d.failure_mean_m,
        d.failure_peak_m,
        p.mean_m,
        p.peak_m,
        p.failure_mean_m,
        p.failure_peak_m
    );
}

/// The demo's lap in its outdoor wind. During the failure (what NFFT is for) the trained φ
/// holds the lap closer on every seed. Over the whole lap, one lap with gusts is a small
/// sample (the corners after the failure dominate it, and even a perfect force model loses
/// to the analytic basis on some seeds: docs/learn.md §5), so that comparison is the mean
/// over five seeds, the demo's own seed 1 first.
#[test]
fn demo_lap_position_error_is_lower_with_the_trained_phi() {
    let (drag, phi) = setups();
    let lap = ScenarioConfig::default();
    let wind = PaperScenario::default().wind;
    let (mut sum_d, mut sum_p) = (0.0, 0.0);
    let seeds = 1..=5u64;
    let n = seeds.clone().count() as f64;
    for seed in seeds {
        let spec = flight_spec(&lap, wind, seed, Controller::Nfft);
        let (d, p) = fly_both(&drag, &phi, &spec);
        print(&format!("demo lap, seed {seed}"), &d, &p);
        assert!(
            p.failure_mean_m < d.failure_mean_m,
            "seed {seed}, failure window: trained φ {:.4} m against analytic {:.4} m",
            p.failure_mean_m,
            d.failure_mean_m
        );
        sum_d += d.mean_m;
        sum_p += p.mean_m;
    }
    let (d, p) = (sum_d / n, sum_p / n);
    eprintln!("demo lap, mean of 5 seeds: analytic {d:.4} m, trained φ {p:.4} m");
    assert!(
        p < d,
        "mean position error, trained φ {p:.4} m against analytic {d:.4} m"
    );
}

/// The evaluation's paper scenario (two laps, four failures, outboard and inboard), its own
/// seed 1 and two more: lower with the trained φ in every flight.
#[test]
fn paper_scenario_position_error_is_lower_with_the_trained_phi() {
    let (drag, phi) = setups();
    for seed in 1..=3u64 {
        let scenario = PaperScenario {
            seed,
            ..PaperScenario::default()
        };
        for set in FailureSet::ALL {
            let spec = scenario.spec(set, Controller::Nfft);
            let (d, p) = fly_both(&drag, &phi, &spec);
            print(
                &format!("paper scenario {}, seed {seed}", set.key()),
                &d,
                &p,
            );
            assert!(
                p.failure_mean_m < d.failure_mean_m,
                "{} seed {seed}, failure windows: trained φ {:.4} m against analytic {:.4} m",
                set.key(),
                p.failure_mean_m,
                d.failure_mean_m
            );
            assert!(
                p.mean_m < d.mean_m,
                "{} seed {seed}: trained φ {:.4} m against analytic {:.4} m",
                set.key(),
                p.mean_m,
                d.mean_m
            );
        }
    }
}

fn evaluate_json(cwd: &Path, phi: Option<&str>) -> std::process::Output {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_nfft"));
    cmd.current_dir(cwd)
        .args(["evaluate", "--quick", "--json", "--jobs", "1", "--out"])
        .arg(cwd.join("out"));
    if let Some(p) = phi {
        cmd.args(["--phi", p]);
    }
    cmd.output().unwrap()
}

/// `nfft evaluate --phi` as a user runs it, from a directory that is not the crate's.
#[test]
fn evaluate_with_phi_flag_from_any_directory() {
    let cwd = std::env::temp_dir().join(format!("nfft-learn-flight-{}", std::process::id()));
    std::fs::create_dir_all(&cwd).unwrap();
    let nfft_error = |out: &std::process::Output| {
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v["mean_position_error_m"]["nfft"].as_f64().unwrap()
    };
    let d = nfft_error(&evaluate_json(&cwd, None));
    let p = nfft_error(&evaluate_json(&cwd, Some(PHI)));
    eprintln!("nfft evaluate --quick: nfft mean position error, analytic {d:.4} m, --phi {p:.4} m");
    assert!(p < d, "--phi {p:.4} m against analytic {d:.4} m");

    let bad = evaluate_json(&cwd, Some("no-such-phi.safetensors"));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success());
    assert!(err.contains("no-such-phi.safetensors"), "{err}");

    // The demo refuses it before it flies (it used to fly without its bridge).
    let demo = std::process::Command::new(env!("CARGO_BIN_EXE_nfft"))
        .current_dir(&cwd)
        .args([
            "demo",
            "--json",
            "--no-baseline",
            "--phi",
            "no-such-phi.safetensors",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&demo.stderr);
    assert!(!demo.status.success() && demo.stdout.is_empty());
    assert!(err.contains("no-such-phi.safetensors"), "{err}");
    let _ = std::fs::remove_dir_all(&cwd);
}
