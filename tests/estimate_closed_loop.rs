//! Issue 4's acceptance in closed loop: the embedded simulator (src/sim: SITL-like physics and
//! the ArduCopter-faithful controller and mixer) flying params/octocopter.toml, the estimator
//! fed its telemetry at ArduPilot-like rates, and the allocation (src/allocate, eq. 32–33)
//! re-mixing from η̂ at 10 Hz as in the paper (§IV-A), the failed motor's row kept nominal.
//! As the bridge does (run/pipeline.rs), an ambiguous estimate is not acted on and the
//! excitation of estimate/excitation.rs is added to the position controller's feed-forward
//! until it resolves. Seeded and in simulated time: the figures are deterministic.

#![allow(clippy::needless_range_loop)]

mod closed_loop_support;

use closed_loop_support::{fly, octocopter, Flight, M};
use nfft::allocate::reference_frames::with_effectiveness;
use nfft::allocate::{Allocator, AllocatorSettings, MaxAuthority, ProgramSettings};
use nfft::estimate::Estimate;
use nfft::evaluate::detection::{grid_point, run_grid, GRID};
use nfft::model::Vehicle;
use nfft::sim::FailureEvent;

/// Exactly `failed` (0-based) below ξ, every other motor above ζ, and not ambiguous.
fn identified(e: &Estimate, failed: &[usize]) -> bool {
    !e.ambiguous
        && (0..M).all(|i| {
            if failed.contains(&i) {
                e.eta[i] <= 0.0
            } else {
                e.eta[i] >= 1.0
            }
        })
}

/// Isolation time after a single complete failure of `motor` (0-based) at `at_s`; the share of
/// updates after it that still show exactly that motor failed; false identifications before.
fn isolation(f: Flight, motor: usize, at_s: f64) -> (Option<f64>, f64, usize, f64) {
    let mut iso = None;
    let mut false_before = 0;
    let (mut after, mut kept) = (0usize, 0usize);
    let mut max_tilt = 0.0f64;
    fly(&f.fail(motor + 1, at_s, 0.0), |r| {
        max_tilt = max_tilt.max(r.tilt_deg);
        if r.t_s < at_s {
            if r.est.eta[..M].iter().any(|&x| x < 1.0) {
                false_before += 1;
            }
        } else {
            let ok = identified(&r.est, &[motor]);
            if iso.is_none() && ok {
                iso = Some(r.t_s - at_s);
            }
            if iso.is_some() {
                after += 1;
                kept += usize::from(ok);
            }
        }
    });
    (
        iso,
        kept as f64 / after.max(1) as f64,
        false_before,
        max_tilt,
    )
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn table(make: fn(u64) -> Flight, rpm: bool, name: &str) -> (f64, f64) {
    let mut times = Vec::new();
    for motor in 0..M {
        let mut f = make(1000 + motor as u64);
        f.rpm = rpm;
        f.duration_s = 8.5;
        let (iso, held, false_before, tilt) = isolation(f, motor, 6.0013);
        println!("{name}: motor {} isolated in {:?} s, held {:.1} % of the time after, peak tilt {tilt:.1}°", motor + 1, iso.map(|t| (t * 1000.0).round() / 1000.0), 100.0 * held);
        assert_eq!(
            false_before,
            0,
            "{name}: false identification before motor {} failed",
            motor + 1
        );
        let t = iso.unwrap_or_else(|| panic!("{name}: motor {} never isolated", motor + 1));
        assert!(
            held >= 0.8,
            "{name}: motor {}: identification held only {:.1} % of the time",
            motor + 1,
            100.0 * held
        );
        times.push(t);
    }
    let worst = times.iter().cloned().fold(0.0, f64::max);
    let med = median(&mut times);
    println!("{name}: median {med:.3} s, worst {worst:.3} s");
    (med, worst)
}

#[test]
fn closed_loop_single_failures_in_hover() {
    let (med, worst) = table(Flight::hover, false, "hover");
    assert!(med <= 0.5 && worst <= 1.0);
}

#[test]
fn closed_loop_single_failures_in_forward_flight_with_wind() {
    let (med, worst) = table(Flight::forward, false, "forward 7.5 m/s");
    assert!(med <= 0.5 && worst <= 1.0);
}

#[test]
fn closed_loop_single_failures_with_rpm() {
    for (make, name) in [
        (Flight::hover as fn(u64) -> Flight, "hover+rpm"),
        (Flight::forward, "forward+rpm"),
    ] {
        let (_, worst) = table(make, true, name);
        assert!(worst <= 0.1, "{name}: worst {worst}");
    }
}

#[test]
fn closed_loop_partial_failure_is_estimated_within_0_15_after_2_s() {
    for (make, name) in [
        (Flight::hover as fn(u64) -> Flight, "hover"),
        (Flight::forward, "forward"),
    ] {
        for motor in [1usize, 3, 6] {
            let mut f = make(1100 + motor as u64).fail(motor, 6.0013, 0.5);
            f.duration_s = 8.1;
            let mut at_2s = None;
            fly(&f, |r| {
                if at_2s.is_none() && r.t_s >= 8.0013 {
                    at_2s = Some(r.est.eta_raw);
                }
            });
            let eta = at_2s.unwrap();
            println!(
                "{name}: motor {motor} at η = 0.5: η̂ {:.3} 2 s later; others {:.2?}",
                eta[motor - 1],
                &eta[..M]
            );
            assert!(
                (eta[motor - 1] - 0.5).abs() <= 0.15,
                "{name} motor {motor}: η̂ {}",
                eta[motor - 1]
            );
        }
    }
}

#[test]
fn closed_loop_recovered_motor_returns_above_zeta_within_2_s() {
    let mut worst = 0.0f64;
    for motor in 1..=M {
        let mut f = Flight::hover(1200 + motor as u64);
        f.failures
            .push(FailureEvent::complete(motor as u8, 5.0013, Some(7.0013)));
        f.duration_s = 9.5;
        let (mut seen, mut back) = (false, None);
        fly(&f, |r| {
            if r.t_s < 7.0013 && r.est.eta[motor - 1] <= 0.0 {
                seen = true;
            }
            if r.t_s >= 7.0013 && back.is_none() && r.est.eta[..M].iter().all(|&x| x >= 1.0) {
                back = Some(r.t_s - 7.0013);
            }
        });
        assert!(seen, "motor {motor} was never identified");
        let t = back.unwrap_or_else(|| panic!("motor {motor} never came back"));
        println!("motor {motor}: all motors back above ζ {t:.3} s after the recovery");
        worst = worst.max(t);
    }
    assert!(worst <= 2.0, "worst {worst}");
}

/// A dead rotor at 7.5 m/s in wind takes its drag with it: the fault model with the rotors' drag
/// (estimate/rotor_drag.rs) explains the data since the onset better than B0 alone does, for
/// an inboard and an outboard rotor on each side.
#[test]
fn closed_loop_rotor_drag_explains_a_dead_rotor_at_speed() {
    for motor in [3usize, 6, 7, 8] {
        let misfit = |rotor_drag: bool| {
            let mut f = Flight::forward(1400 + motor as u64);
            f.rotor_drag = Some(rotor_drag);
            f.failures
                .push(FailureEvent::complete(motor as u8, 6.0013, None));
            f.duration_s = 6.6;
            let (mut sum, mut n) = (0.0, 0usize);
            fly(&f, |r| {
                if (6.05..6.5).contains(&r.t_s) {
                    sum += r.misfit_truth.0;
                    n += 1;
                }
            });
            sum / n.max(1) as f64
        };
        let (with, without) = (misfit(true), misfit(false));
        println!("motor {motor} dead at 7.5 m/s: the truth's misfit {with:.3} with rotor drag, {without:.3} with B0 alone");
        assert!(
            with < 0.5 * without,
            "motor {motor}: {with} against {without}"
        );
    }
}

#[test]
fn closed_loop_no_false_identification_in_ten_minutes_of_aggressive_flight_with_gusts() {
    figure8_in_gusts(false);
}

/// The same with ESC rpm: no healthy rotor's speed may cap it below ζ, however hard the
/// allocation swings its command.
#[test]
fn closed_loop_no_false_identification_in_ten_minutes_of_aggressive_flight_with_rpm() {
    figure8_in_gusts(true);
}

fn figure8_in_gusts(rpm: bool) {
    let mut f = Flight::forward(1300);
    f.duration_s = 600.0;
    f.figure8 = Some((25.0, 12.0));
    f.turbulence_mps = 2.0;
    f.rpm = rpm;
    let mut lowest_cap = f64::INFINITY;
    let (mut n, mut false_ids, mut max_tilt, mut min_raw) = (0usize, 0usize, 0.0f64, 1.0f64);
    let mut first = None;
    let (mut alarms, mut was_alarm, mut innovations) = (0usize, false, Vec::new());
    fly(&f, |r| {
        n += 1;
        // The detection stage at its shipped setting, and its input for the whole grid.
        if r.est.detection.alarm && !was_alarm {
            alarms += 1;
        }
        was_alarm = r.est.detection.alarm;
        let t_us = (r.t_s * 1e6).round() as u64;
        let dt = innovations
            .last()
            .map_or(0.0, |&(t, _, _)| t_us.saturating_sub(t) as f64 * 1e-6);
        innovations.push((t_us, dt, r.est.innovation));
        max_tilt = max_tilt.max(r.tilt_deg);
        min_raw = r.est.eta_raw[..M].iter().cloned().fold(min_raw, f64::min);
        lowest_cap = r.rpm_eta_max[..M]
            .iter()
            .cloned()
            .fold(lowest_cap, f64::min);
        if r.est.eta[..M].iter().any(|&x| x < 1.0) {
            false_ids += 1;
            first.get_or_insert((r.t_s, r.est.eta_raw));
        }
    });
    println!("rpm {rpm}: {n} updates over 600 s of figure-8s in 2 m/s gusts: peak tilt {max_tilt:.1}°, lowest raw η̂ {min_raw:.3}, lowest rpm cap {lowest_cap:.3}, false identifications {false_ids}, first {first:?}");
    let (_, grid) = run_grid(&innovations, 0..u64::MAX, None);
    let per_point: Vec<_> = (0..GRID).map(|k| (grid_point(k), grid[k])).collect();
    println!(
        "rpm {rpm}: detection alarms at the shipped setting {alarms}; per (nu, h): {per_point:?}"
    );
    assert!(max_tilt > 15.0, "not aggressive: {max_tilt}");
    assert_eq!(alarms, 0, "the detection stage alarmed in healthy flight");
    if rpm {
        assert!(lowest_cap.is_finite(), "rpm never bounded anything");
    }
    assert_eq!(false_ids, 0);
}

/// Whether the allocation (eq. 32–33 with its checks) keeps all four axes with motors `a` and
/// `b` (1-based) dead.
fn allocation_keeps_all_axes(vehicle: &Vehicle, a: usize, b: usize) -> bool {
    let b0 = vehicle.b0();
    let program = MaxAuthority::new(
        &b0,
        ProgramSettings {
            hover_throttle: vehicle.hover_thrust_fraction(),
            ..ProgramSettings::default()
        },
    )
    .unwrap();
    let nominal = program.nominal().clone();
    let mut alloc = Allocator::new(program, Some(nominal), AllocatorSettings::default());
    let mut eta = [1.0; M];
    eta[a - 1] = 0.0;
    eta[b - 1] = 0.0;
    alloc.step(&with_effectiveness(&b0, &eta)) == nfft::allocate::Decision::Applied
}

#[test]
fn closed_loop_double_failures_where_the_allocation_keeps_control() {
    // Every pair the allocation can still fly on all four axes. Four of them are ambiguous in
    // steady hover: the opposite same-spin pairs 3+6 / 4+5 (outboard CCW) and 1+2 / 7+8
    // (inboard CW) each produce the other's residual. The estimator reports that ambiguity,
    // the mixer stays as it is, and the excitation separates them (docs/estimator.md).
    let vehicle = octocopter();
    let at = 6.0013;
    let mut report = Vec::new();
    let mut excitation_s = Vec::new();
    for a in 1..=M {
        for b in a + 1..=M {
            if !allocation_keeps_all_axes(&vehicle, a, b) {
                println!("motors {a} + {b}: the allocation gives up an axis; not tested");
                continue;
            }
            let mut f = Flight::hover(1400 + (a * 8 + b) as u64)
                .fail(a, at, 0.0)
                .fail(b, at, 0.0);
            f.duration_s = 9.0;
            let mut iso = None;
            let (mut excited_s, mut tilt, mut last_n, mut last_ok) = (0.0, 0.0f64, 0, 0);
            let mut wrong = 0usize;
            fly(&f, |r| {
                if r.t_s < at {
                    return;
                }
                if !r.est.ambiguous
                    && (0..M).any(|i| i != a - 1 && i != b - 1 && r.est.eta[i] <= 0.0)
                {
                    wrong += 1;
                }
                let ok = identified(&r.est, &[a - 1, b - 1]);
                if iso.is_none() && ok {
                    iso = Some(r.t_s - at);
                }
                if r.exciting {
                    excited_s += 1.0 / 400.0;
                }
                tilt = tilt.max(r.tilt_deg);
                if r.t_s >= f.duration_s - 1.0 {
                    last_n += 1;
                    last_ok += usize::from(ok);
                }
            });
            let held = last_ok as f64 / last_n.max(1) as f64;
            println!(
                "motors {a} + {b}: isolated in {:?} s, excited {excited_s:.2} s, peak tilt {tilt:.1}°, identified {:.0} % of the last second",
                iso.map(|t| (t * 1000.0).round() / 1000.0),
                100.0 * held
            );
            report.push(((a, b), iso, held, tilt));
            excitation_s.push(((a, b), excited_s, wrong));
        }
    }
    // The four pairs steady hover cannot separate need the excitation, and ArduCopter's
    // offset shaper (sim/fc/offsets.rs) caps it: turning 1 m/s² at 2 Hz asks for 12.6 m/s³ of
    // jerk where PSC_JERK_NE allows 5, so the outboard pairs take longer and the inboard ones
    // may stay ambiguous (docs/estimator.md, "Ambiguous failures").
    const AMBIGUOUS_IN_HOVER: [(usize, usize); 4] = [(1, 2), (7, 8), (3, 6), (4, 5)];
    let missed: Vec<_> = report
        .iter()
        .filter(|(p, t, _, _)| !AMBIGUOUS_IN_HOVER.contains(p) && t.is_none_or(|t| t > 1.0))
        .collect();
    let worst = report.iter().filter_map(|r| r.1).fold(0.0f64, f64::max);
    println!(
        "{} pairs tested, worst isolation {worst:.3} s, {} not isolated within 1 s: {missed:?}",
        report.len(),
        missed.len()
    );
    assert!(report.len() >= 24, "only {} pairs flyable", report.len());
    assert!(missed.is_empty(), "not isolated within 1 s: {missed:?}");
    for pair in AMBIGUOUS_IN_HOVER {
        let (_, excited, wrong) = *excitation_s.iter().find(|(p, _, _)| *p == pair).unwrap();
        let (_, iso, _, tilt) = *report.iter().find(|r| r.0 == pair).unwrap();
        assert!(excited > 0.5, "{pair:?}: excitation {excited} s");
        // Never the twin: a healthy motor named while the estimate claims to know.
        assert_eq!(
            wrong, 0,
            "{pair:?}: a healthy motor named in {wrong} updates"
        );
        if matches!(pair, (3, 6) | (4, 5)) {
            // Outboard: the excitation separates them. Within 3 s, as in the bridge's own
            // loop (pipeline_ambiguity): the thrust row's verdict waits for the search to find
            // the pair alone, which the jerk-limited excitation takes 0.5–2.6 s to make so.
            assert!(
                iso.is_some_and(|t| t <= 3.0),
                "{pair:?}: isolated in {iso:?} s"
            );
        } else if iso.is_none() {
            // Inboard, unresolved: reported ambiguous, no healthy motor named, and the vehicle
            // flies on the nominal mixer.
            assert_eq!(
                wrong, 0,
                "{pair:?}: a healthy motor named in {wrong} updates"
            );
            assert!(tilt < 10.0, "{pair:?}: peak tilt {tilt:.1}°");
        }
    }
}
