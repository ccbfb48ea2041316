//! Issue #8's acceptance on the `--quick` subset of `nfft evaluate`: the paper's scenario for
//! every controller and the smaller Monte-Carlo campaign, flown in-process through the
//! bridge's own pipeline. Seeded and in simulated time: the figures are deterministic.

use std::sync::OnceLock;

use nfft::evaluate::monte_carlo::CampaignPlan;
use nfft::evaluate::paper::{FailureSet, PaperScenario};
use nfft::evaluate::{
    evaluate, fly, Acceptance, Controller, EvalSetup, Evaluation, EvaluationPlan,
};

fn setup() -> EvalSetup {
    EvalSetup::shipped().expect("shipped vehicle and estimator files")
}

/// The quick evaluation, flown once for every test of this file.
fn quick() -> &'static Evaluation {
    static EV: OnceLock<Evaluation> = OnceLock::new();
    EV.get_or_init(|| {
        let ev = evaluate(&setup(), &EvaluationPlan::quick(), &|| {}).expect("quick evaluation");
        println!("{:#?}", Acceptance::of(&ev));
        ev
    })
}

#[test]
fn nfft_cuts_mean_position_error_by_40_percent_against_baseline() {
    let a = Acceptance::of(quick());
    assert!(
        a.position_error_reduction >= 0.40,
        "NFFT's mean position error is {:.0} % below Baseline's, wanted >= 40 %",
        100.0 * a.position_error_reduction
    );
}

#[test]
fn nfft_cuts_outboard_mean_peak_yaw_by_40_percent_against_baseline() {
    let a = Acceptance::of(quick());
    assert!(
        a.outboard_yaw_reduction >= 0.40,
        "NFFT's outboard mean peak yaw is {:.0} % below Baseline's, wanted >= 40 %",
        100.0 * a.outboard_yaw_reduction
    );
}

#[test]
fn nfft_outboard_mean_peak_yaw_is_within_twice_omniscient() {
    let a = Acceptance::of(quick());
    assert!(
        a.outboard_yaw_over_omniscient <= 2.0,
        "NFFT / Omniscient outboard mean peak yaw = {:.2}",
        a.outboard_yaw_over_omniscient
    );
}

/// Issue #20: with the failure named in ~45 ms the outboard peaks are within 2× of knowing it
/// at once; and yaw and position error are not worse than before the fast confirmation at
/// speed (2.28° peak yaw, 0.200 m).
#[test]
fn nfft_outboard_peak_roll_and_pitch_are_within_twice_omniscient() {
    let ev = quick();
    let nfft = ev
        .paper
        .get(FailureSet::Outboard, Controller::Nfft)
        .unwrap();
    let omni = ev
        .paper
        .get(FailureSet::Outboard, Controller::Omniscient)
        .unwrap();
    let (n, o) = (&nfft.table, &omni.table);
    println!(
        "outboard peak roll / pitch / yaw, NFFT {:.2} / {:.2} / {:.2}°, Omniscient {:.2} / {:.2} / {:.2}°; position error {:.3} m",
        n.roll.max, n.pitch.max, n.yaw.max, o.roll.max, o.pitch.max, o.yaw.max, nfft.mean_position_error_m
    );
    assert!(
        n.roll.max <= 2.0 * o.roll.max,
        "roll {} against {}",
        n.roll.max,
        o.roll.max
    );
    assert!(
        n.pitch.max <= 2.0 * o.pitch.max,
        "pitch {} against {}",
        n.pitch.max,
        o.pitch.max
    );
    assert!(n.yaw.max <= 2.28, "yaw {}", n.yaw.max);
    assert!(
        nfft.mean_position_error_m <= 0.200,
        "{}",
        nfft.mean_position_error_m
    );
}

#[test]
fn monte_carlo_has_no_false_identification() {
    let ev = quick();
    let bad: Vec<_> = ev
        .campaign
        .iter()
        .filter(|o| o.false_identifications > 0)
        .collect();
    assert!(bad.is_empty(), "false identifications: {bad:#?}");
    assert!(ev.summary.nominal_runs >= 2 && ev.summary.nominal_flight_s >= 60.0);
}

#[test]
fn monte_carlo_detects_99_percent_of_complete_failures() {
    let s = quick().summary;
    println!("{s:#?}");
    assert_eq!(s.complete_failures, 16, "every motor, hover and 7.5 m/s");
    assert!(
        s.complete_detection_rate() >= 0.99,
        "{} of {} complete failures detected",
        s.complete_detected,
        s.complete_failures
    );
    // The paper's claim: isolation in under a second.
    assert!(
        s.complete_isolation_s.max < 1.0,
        "{:?}",
        s.complete_isolation_s
    );
}

#[test]
fn every_controller_does_what_it_says() {
    let ev = quick();
    for set in FailureSet::ALL {
        for c in Controller::ALL {
            let r = ev.paper.get(set, c).expect("every controller flown");
            assert_eq!(r.events.len(), 4, "{set:?} {c:?}: four failure events");
            let tables = r
                .mixers_applied
                .iter()
                .filter(|(_, nominal)| !nominal)
                .count();
            match c {
                // No bridge, or the Neural-Fly-only estimator (η̂ held at 1): nothing identified,
                // and no table ever reaches the mixer.
                Controller::Baseline | Controller::NeuralFly => {
                    assert_eq!(r.events_isolated, 0, "{set:?} {c:?}");
                    assert!(r.mixers_applied.is_empty(), "{set:?} {c:?}");
                }
                _ => {
                    assert_eq!(r.events_isolated, 4, "{set:?} {c:?}");
                    assert!(tables >= 4, "{set:?} {c:?}: {:?}", r.mixers_applied);
                }
            }
        }
        // Omniscient knows the onset: its table is loaded one latency and one script loop
        // later, before the estimator could have confirmed anything.
        let omni = ev.paper.get(set, Controller::Omniscient).expect("flown");
        let nfft = ev.paper.get(set, Controller::Nfft).expect("flown");
        let onset = ev.paper.scenario.onsets_s()[0];
        let first = |r: &nfft::evaluate::paper::ControllerResult| {
            r.mixers_applied
                .iter()
                .find(|(t, nominal)| !nominal && *t >= onset)
                .map(|(t, _)| t - onset)
                .expect("a table after the onset")
        };
        // PX4-style zeroes the failed column and pseudo-inverts: another table than eq. 32–33's.
        let px4 = ev.paper.get(set, Controller::Px4Style).expect("flown");
        // The first table the allocation produced that is not the nominal one.
        let first_table = |r: &nfft::evaluate::paper::ControllerResult| {
            let nominal = r.estimates.first().and_then(|f| f.table);
            r.estimates
                .iter()
                .map(|row| row.table)
                .find(|t| t.is_some() && *t != nominal)
                .flatten()
        };
        assert!(
            first_table(px4).is_some(),
            "{set:?}: PX4-style produced no table"
        );
        assert_ne!(
            first_table(px4),
            first_table(nfft),
            "{set:?}: PX4-style flew NFFT's table"
        );
        let (o, n) = (first(omni), first(nfft));
        println!("{set:?}: first table {o:.3} s (omniscient), {n:.3} s (NFFT) after the onset");
        assert!(o <= 0.04, "omniscient table {o} s after the onset");
        assert!(n > o && n < 1.0, "NFFT table {n} s after the onset");
    }
}

#[test]
fn a_flight_is_a_pure_function_of_its_spec() {
    let s = setup();
    let mut spec = PaperScenario::default().spec(FailureSet::Outboard, Controller::Nfft);
    spec.route_s = 10.0;
    let (a, b) = (fly(&s, &spec).unwrap(), fly(&s, &spec).unwrap());
    assert_eq!(a.truth, b.truth);
    assert_eq!(a.events, b.events);
    spec.seed += 1;
    let c = fly(&s, &spec).unwrap();
    assert_ne!(a.truth, c.truth, "the seed must matter");
}

#[test]
fn quick_campaign_is_a_subset_of_the_full_one() {
    let (q, f) = (CampaignPlan::quick(), CampaignPlan::full());
    let (qr, fr) = (q.runs(8), f.runs(8));
    assert_eq!(fr.len(), 8 * 4 * 8 * 2 + 4 * 8);
    assert!(qr.iter().all(|r| fr.contains(r)));
}

#[test]
fn cli_quick_json_has_the_issues_keys_and_writes_the_report() {
    let dir = std::env::temp_dir().join(format!("nfft-evaluate-test-{}", std::process::id()));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args(["evaluate", "--quick", "--json", "--out"])
        .arg(&dir)
        .output()
        .expect("nfft runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.stderr.is_empty(),
        "no progress bar with --json: {:?}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    for set in ["inboard", "outboard"] {
        for c in ["baseline", "neural_fly", "nfft", "omniscient", "px4_style"] {
            for axis in ["roll", "pitch", "yaw"] {
                for k in ["max", "mean"] {
                    let x = &v["table1"][set][c][axis][k];
                    assert!(
                        x.as_f64().is_some_and(|x| x.is_finite() && x >= 0.0),
                        "table1.{set}.{c}.{axis}.{k} = {x}"
                    );
                }
            }
            assert!(
                v["mean_position_error_m"][c]
                    .as_f64()
                    .is_some_and(|x| x > 0.0),
                "{c}"
            );
        }
    }
    let mc = &v["monte_carlo"];
    for k in ["runs", "failures", "detected", "false_identifications"] {
        assert!(mc[k].as_u64().is_some(), "monte_carlo.{k} = {}", mc[k]);
    }
    for k in ["median", "p95", "max"] {
        assert!(
            mc["isolation_s"][k].as_f64().is_some(),
            "monte_carlo.isolation_s.{k}"
        );
    }
    // The same numbers as the library's, flown in another process.
    let ev = quick();
    assert_eq!(
        v["table1"]["outboard"]["nfft"]["yaw"]["mean"].as_f64(),
        Some(
            ev.paper
                .get(FailureSet::Outboard, Controller::Nfft)
                .unwrap()
                .table
                .yaw
                .mean
        )
    );
    let report = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
    assert!(report.contains("Table I") && report.contains("Monte Carlo"));
    for f in [
        "table1.csv",
        "fig5_nfft_outboard.csv",
        "fig6_mean_error.csv",
        "fig7_position_error.csv",
        "monte_carlo.csv",
    ] {
        assert!(dir.join(f).exists(), "{f}");
    }
    for png in [
        "fig5_nfft_outboard_eta.png",
        "fig5_nfft_outboard_allocation.png",
        "fig5_nfft_outboard_residual_force.png",
        "fig6_attitude_inboard.png",
        "fig6_attitude_outboard.png",
        "fig7_position_error.png",
        "fig7_mean_position_error.png",
        "table1_inboard.png",
        "table1_outboard.png",
        "isolation_histogram.png",
    ] {
        let bytes = std::fs::read(dir.join(png)).unwrap_or_default();
        assert!(
            bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000,
            "{png}: {} bytes",
            bytes.len()
        );
        assert!(report.contains(png), "report links {png}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
