//! Issue 16's closed-loop table: every pair of the octocopter's motors losing thrust together,
//! at 25 %, 50 % and 70 % of it kept, in hover and at 7.5 m/s (wind and turbulence), with and
//! without ESC rpm, in the closed loop of tests/closed_loop_support. Seeded, in simulated
//! time: the table is deterministic, and docs/estimator.md carries it.
//!
//! - With rpm the failure is a slowed motor (a weak ESC or motor: its rpm shows the loss).
//! - Without rpm it is a damaged propeller turning at full speed, which rpm could not see
//!   either.
//!
//! Each flight ends as one of:
//! - identified: exactly the two motors named (raw η̂ below ζ, neither ambiguous nor in
//!   doubt), held;
//! - ambiguous: the estimate says it cannot tell, the failed motors among its candidates;
//! - missed: neither;
//! - wrong: a healthy motor named for 50 ms or more, neither ambiguous nor in doubt, at any
//!   time after the onset.
//!
//! Each flight is also classified as the bridge reports it: its event detector
//! (run/events.rs) over the estimates, with its confirmation and second-failure rule.
//!
//! Asserted: with rpm, at the fractions 25 % and 50 %, no flight the vehicle survives (peak tilt
//! under `FLYABLE_TILT_DEG`) is wrong or missed in hover by the raw criterion; with rpm at every
//! fraction, hover and 7.5 m/s, no flight at all is wrong or missed as the bridge reports it
//! (issue 16; rpm.margin 0.03 puts a 70 % rotor's ceiling under ζ), and in hover at 70 % every
//! pair, twins too, is named. Without rpm issue 16 asks for more than holds (docs/estimator.md,
//! "Known limits"): at 7.5 m/s the closed loop still names a healthy motor in 12 flights, 7 of
//! them at 70 %. Also asserted without rpm: in hover no flight at any fraction is named wrong,
//! by the raw criterion or as the bridge reports it (the doubt, estimate/effectiveness.rs).

#![allow(clippy::needless_range_loop)]

mod closed_loop_support;

use closed_loop_support::{estimator_config, fly, octocopter, Flight, M};
use nfft::run::events::{Alarm, EventDetector, EventKind, DEFAULT_CONFIRM_MS};
use nfft::sim::FailureKind;

const AT_S: f64 = 6.0013;
const AFTER_S: f64 = 4.0;
const FRACTIONS: [f64; 3] = [0.25, 0.5, 0.7];
/// How long a wrong motor must stay named to count (the bridge confirms over 50 ms).
const CONFIRM_S: f64 = 0.05;
/// Beyond this the vehicle is departing: the pair takes more than the allocation can give.
const FLYABLE_TILT_DEG: f64 = 45.0;
/// rpm proved these losses at a margin of 0.1 already (κ + margin < ζ); 70 % since 0.03.
const PROVEN_BY_RPM: [f64; 2] = [0.25, 0.5];

#[derive(Clone, Copy, Debug, PartialEq)]
enum Outcome {
    Identified { after_s: f64 },
    Ambiguous,
    Missed,
    Wrong { motor: usize, after_s: f64 },
}

struct Cell {
    pair: (usize, usize),
    fraction: f64,
    forward: bool,
    rpm: bool,
    outcome: Outcome,
    /// The same flight as the bridge reports it: its event detector (run/events.rs) over the
    /// estimates it may act on.
    bridge: Outcome,
    tilt_deg: f64,
}

/// A flight's outcome: a wrong motor named at any time outranks the pair named and held to
/// the end (`held_since`, s after the onset), which outranks an ambiguity at the end.
fn classify(
    wrong: Option<(usize, f64)>,
    held_since: Option<f64>,
    ambiguous_at_end: bool,
) -> Outcome {
    match (wrong, held_since) {
        (Some((motor, after_s)), _) => Outcome::Wrong { motor, after_s },
        (None, Some(after_s)) => Outcome::Identified { after_s },
        _ if ambiguous_at_end => Outcome::Ambiguous,
        _ => Outcome::Missed,
    }
}

fn fly_pair(a: usize, b: usize, fraction: f64, forward: bool, rpm: bool) -> Cell {
    let seed = 1600 + (a * 8 + b) as u64 + (fraction * 100.0) as u64 * 64;
    let base = if forward {
        Flight::forward(seed)
    } else {
        Flight::hover(seed)
    };
    let kind = if rpm {
        FailureKind::Slowed {
            effectiveness: fraction,
        }
    } else {
        FailureKind::Partial {
            effectiveness: fraction,
        }
    };
    let mut f = base.fail_with(a, AT_S, kind).fail_with(b, AT_S, kind);
    f.rpm = rpm;
    f.duration_s = AT_S + AFTER_S;
    let failed = [a - 1, b - 1];
    let zeta = 0.75;
    let mut first_identified = None;
    let mut named_since = [None::<f64>; M];
    let mut wrong = None;
    let (mut last_n, mut last_ok, mut last_ambiguous) = (0usize, 0usize, 0usize);
    let mut tilt = 0.0f64;
    let trace = std::env::var_os("TRACE").is_some();
    // TRACE=all: the whole flight, not only the first 2 s after the onset.
    let trace_s = if std::env::var("TRACE").is_ok_and(|v| v == "all") {
        AFTER_S
    } else {
        2.0
    };
    let mut k = 0usize;
    let vehicle = octocopter();
    let eff = estimator_config(&vehicle).effectiveness;
    let mut detector =
        EventDetector::as_bridge_runs_it(eff.zeta, eff.xi, DEFAULT_CONFIRM_MS, &vehicle.b0());
    let mut events = Vec::new();
    fly(&f, |r| {
        // From take-off: an event before the onset is as wrong as one after it.
        let ms = (r.t_s * 1000.0).round() as u64;
        detector.observe_estimate(
            ms,
            &r.est.eta_raw[..M],
            &r.rpm_eta_max[..M],
            r.est.ambiguous,
            r.est.doubted,
            Alarm {
                raised: r.est.detection.alarm,
                young_test: r.est.young_test,
            },
            &mut events,
        );
        if r.t_s < AT_S {
            return;
        }
        k += 1;
        if trace && k.is_multiple_of(20) && r.t_s < AT_S + trace_s {
            let round = |v: &[f64]| {
                v.iter()
                    .map(|x| (x * 100.0).round() / 100.0)
                    .collect::<Vec<_>>()
            };
            println!(
                "{:.3} amb {} hold {} raw {:?} u {:?} misfit est {:.2e}/{:.2e} truth {:.2e}/{:.2e} tilt {:.0}",
                r.t_s - AT_S,
                r.est.ambiguous,
                r.est.onset_hold,
                round(&r.est.eta_raw[..M]),
                round(&r.u[..M]),
                r.misfit_estimate.0,
                r.misfit_estimate.1,
                r.misfit_truth.0,
                r.misfit_truth.1,
                r.tilt_deg
            );
        }
        tilt = tilt.max(r.tilt_deg);
        let e = &r.est;
        for i in 0..M {
            let named = !e.ambiguous && !e.doubted && e.eta_raw[i] < zeta;
            named_since[i] = if named {
                named_since[i].or(Some(r.t_s))
            } else {
                None
            };
            if let Some(t0) = named_since[i] {
                if !failed.contains(&i) && r.t_s - t0 >= CONFIRM_S && wrong.is_none() {
                    wrong = Some((i + 1, t0 - AT_S));
                }
            }
        }
        let ok = !e.ambiguous
            && !e.doubted
            && (0..M).all(|i| (e.eta_raw[i] < zeta) == failed.contains(&i));
        if ok && first_identified.is_none() {
            first_identified = Some(r.t_s - AT_S);
        }
        if r.t_s >= f.duration_s - 1.0 {
            last_n += 1;
            last_ok += usize::from(ok);
            let candidates = failed.iter().all(|&i| e.candidates & (1 << i) != 0);
            last_ambiguous += usize::from(e.ambiguous && candidates);
        }
    });
    let ambiguous_at_end = last_ambiguous * 2 >= last_n;
    let outcome = classify(
        wrong,
        first_identified.filter(|_| last_ok * 10 >= last_n * 9),
        ambiguous_at_end,
    );
    let identified = |i: usize| {
        events
            .iter()
            .find(|e| e.kind == EventKind::Identified && e.motor == i + 1)
            .map(|e| e.confirmed_ms as f64 / 1000.0 - AT_S)
    };
    let wrong_event = (0..M)
        .filter(|i| !failed.contains(i))
        .filter_map(|i| identified(i).map(|t| (i + 1, t)))
        .min_by(|x, y| x.1.total_cmp(&y.1));
    let both: Option<Vec<f64>> = failed.iter().map(|&i| identified(i)).collect();
    let still_held = failed.iter().all(|&i| detector.is_degraded(i));
    let bridge = classify(
        wrong_event,
        both.filter(|_| still_held)
            .map(|t| t.into_iter().fold(0.0, f64::max)),
        ambiguous_at_end,
    );
    Cell {
        pair: (a, b),
        fraction,
        forward,
        rpm,
        outcome,
        bridge,
        tilt_deg: tilt,
    }
}

#[test]
fn every_pair_at_three_fractions_in_hover_and_forward_flight_with_and_without_rpm() {
    let mut cells = Vec::new();
    for rpm in [true, false] {
        for forward in [false, true] {
            for fraction in FRACTIONS {
                for a in 1..=M {
                    for b in a + 1..=M {
                        cells.push(fly_pair(a, b, fraction, forward, rpm));
                    }
                }
            }
        }
    }
    // The tables docs/estimator.md carries: one row per pair, one column per condition.
    print_table(&cells, |c| c.outcome);
    println!("As the bridge reports it:");
    print_table(&cells, |c| c.bridge);
    summarise(&cells, |c| c.outcome, "");
    summarise(&cells, |c| c.bridge, "as the bridge reports it, ");
    let bridge_failed: Vec<String> = cells
        .iter()
        .filter(|c| matches!(c.bridge, Outcome::Wrong { .. } | Outcome::Missed))
        .map(|c| {
            format!(
                "{} {}+{} at {} {}: {:?}",
                if c.rpm { "rpm" } else { "no rpm" },
                c.pair.0,
                c.pair.1,
                c.fraction,
                if c.forward { "7.5 m/s" } else { "hover" },
                c.bridge
            )
        })
        .collect();
    println!("as the bridge reports it, wrong or missed: {bridge_failed:#?}");
    let bad: Vec<_> = cells
        .iter()
        .filter(|c| c.rpm && !c.forward && PROVEN_BY_RPM.contains(&c.fraction))
        .filter(|c| c.tilt_deg < FLYABLE_TILT_DEG)
        .filter(|c| matches!(c.outcome, Outcome::Wrong { .. } | Outcome::Missed))
        .map(|c| (c.pair, c.fraction, c.forward, c.outcome, c.tilt_deg))
        .collect();
    let departed: Vec<_> = cells
        .iter()
        .filter(|c| c.tilt_deg >= FLYABLE_TILT_DEG)
        .map(|c| (c.pair, c.fraction, c.forward, c.rpm))
        .collect();
    println!("departed (peak tilt >= {FLYABLE_TILT_DEG}°): {departed:?}");
    assert!(
        bad.is_empty(),
        "hover with rpm: {} flyable flights wrong or missed: {bad:?}",
        bad.len()
    );
    // As the bridge reports it (its confirmation and its second-failure rule), with rpm no
    // flight is wrong or missed at any fraction, hover or 7.5 m/s, even those that depart.
    let bad_reported: Vec<_> = cells
        .iter()
        .filter(|c| c.rpm)
        .filter(|c| matches!(c.bridge, Outcome::Wrong { .. } | Outcome::Missed))
        .map(|c| (c.pair, c.fraction, c.forward, c.bridge, c.tilt_deg))
        .collect();
    assert!(
        bad_reported.is_empty(),
        "with rpm, as the bridge reports it: {} flights wrong or missed: {bad_reported:?}",
        bad_reported.len()
    );
    // In hover at 70 % every pair is named exactly and held, the same-spin opposite twins too:
    // at a ceiling under ζ rpm proves each rotor's own loss, which the moments cannot.
    let hover_70: Vec<_> = cells
        .iter()
        .filter(|c| c.rpm && !c.forward && c.fraction == 0.7)
        .filter(|c| !matches!(c.outcome, Outcome::Identified { .. }))
        .map(|c| (c.pair, c.outcome))
        .collect();
    assert!(
        hover_70.is_empty(),
        "rpm, hover, 70 %: not identified {hover_70:?}"
    );
    // Without rpm, in hover, no flight is named wrong, at any fraction, by either criterion.
    // - The mixed-spin pairs 135° apart at 70 % kept fit the one rotor between them almost as
    //   well (docs/estimator.md, "Identifiability without rpm"): the doubt reports them
    //   ambiguous instead of naming that rotor, and the excitation then names some. Before
    //   the doubt all eight named the rotor between in 0.47–0.50 s.
    // - The same-spin pairs 90° apart at 70 % (3+4, 3+5, 5+6) were read as the other-spin
    //   rotor between them, the doubt let go as its η̂ fell below 0.4, and it was named at
    //   0.36 s: a doubt that has held now outlives that fall.
    // - 3+4 and 3+5 at 50 % were read as that rotor too, falling through 0.4 before the doubt
    //   had held, and named at 0.16 s: a rotor another set fits 2.4 times better stays in
    //   doubt below 0.4 (`NEAR_COMPLETE_DOUBT`).
    let hover_wrong: Vec<_> = cells
        .iter()
        .filter(|c| !c.rpm && !c.forward)
        .filter(|c| {
            matches!(c.outcome, Outcome::Wrong { .. }) || matches!(c.bridge, Outcome::Wrong { .. })
        })
        .map(|c| (c.pair, c.fraction, c.outcome, c.bridge))
        .collect();
    assert!(
        hover_wrong.is_empty(),
        "no rpm, hover: named wrong {hover_wrong:?}"
    );
    // Most pairs at these fractions are flyable: the filter above cannot hide the table.
    let flyable = cells
        .iter()
        .filter(|c| c.rpm && !c.forward && PROVEN_BY_RPM.contains(&c.fraction))
        .filter(|c| c.tilt_deg < FLYABLE_TILT_DEG)
        .count();
    assert!(flyable >= 50, "only {flyable} of 56 flights flyable");
}

/// One row per pair, one column per condition, of the outcome `pick` reads.
fn print_table(cells: &[Cell], pick: fn(&Cell) -> Outcome) {
    println!("| pair | rpm hover 0.25 / 0.5 / 0.7 | rpm 7.5 m/s | no rpm hover | no rpm 7.5 m/s |");
    println!("|---|---|---|---|---|");
    let word = |o: Outcome| match o {
        Outcome::Identified { after_s } => format!("{after_s:.2}"),
        Outcome::Ambiguous => "amb".to_string(),
        Outcome::Missed => "MISSED".to_string(),
        Outcome::Wrong { motor, after_s } => format!("WRONG m{motor} {after_s:.2}"),
    };
    for a in 1..=M {
        for b in a + 1..=M {
            let mut row = format!("| {a}+{b} |");
            for (rpm, forward) in [(true, false), (true, true), (false, false), (false, true)] {
                let v: Vec<String> = FRACTIONS
                    .iter()
                    .map(|&fr| {
                        let c = cells
                            .iter()
                            .find(|c| {
                                c.pair == (a, b)
                                    && c.fraction == fr
                                    && c.forward == forward
                                    && c.rpm == rpm
                            })
                            .unwrap();
                        word(pick(c))
                    })
                    .collect();
                row += &format!(" {} |", v.join(" / "));
            }
            println!("{row}");
        }
    }
}

/// Counts and isolation times over `cells`, by rpm, of the outcome `pick` reads.
fn summarise(cells: &[Cell], pick: fn(&Cell) -> Outcome, label: &str) {
    let count = |rpm: bool, f: &dyn Fn(Outcome) -> bool| {
        cells.iter().filter(|c| c.rpm == rpm && f(pick(c))).count()
    };
    for rpm in [true, false] {
        let mut times: Vec<f64> = cells
            .iter()
            .filter(|c| c.rpm == rpm)
            .filter_map(|c| match pick(c) {
                Outcome::Identified { after_s } => Some(after_s),
                _ => None,
            })
            .collect();
        times.sort_by(f64::total_cmp);
        let tilt = cells
            .iter()
            .filter(|c| c.rpm == rpm)
            .map(|c| c.tilt_deg)
            .fold(0.0, f64::max);
        println!(
            "{label}{}: identified {}, ambiguous {}, missed {}, wrong {}; isolation median {:.3} s, worst {:.3} s; peak tilt {tilt:.1}°",
            if rpm { "rpm" } else { "no rpm" },
            times.len(),
            count(rpm, &|o| o == Outcome::Ambiguous),
            count(rpm, &|o| o == Outcome::Missed),
            count(rpm, &|o| matches!(o, Outcome::Wrong { .. })),
            times.get(times.len() / 2).copied().unwrap_or(f64::NAN),
            times.last().copied().unwrap_or(f64::NAN),
        );
    }
}

/// One flight's trace, for diagnosis: A=2 B=3 FR=0.5 [FWD=1] [RPM=1]
/// `cargo test --release --test estimate_pair_table trace -- --ignored --nocapture`.
#[test]
#[ignore]
fn trace() {
    let var = |k: &str| std::env::var(k).ok();
    let a: usize = var("A").and_then(|v| v.parse().ok()).unwrap_or(2);
    let b: usize = var("B").and_then(|v| v.parse().ok()).unwrap_or(3);
    let fr: f64 = var("FR").and_then(|v| v.parse().ok()).unwrap_or(0.5);
    let c = fly_pair(a, b, fr, var("FWD").is_some(), var("RPM").is_some());
    println!(
        "{:?} bridge {:?} tilt {:.1}",
        c.outcome, c.bridge, c.tilt_deg
    );
}
