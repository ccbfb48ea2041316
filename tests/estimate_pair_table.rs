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
//! - identified: exactly the two motors named (raw η̂ below ζ, unambiguous), held;
//! - ambiguous: the estimate says it cannot tell, the failed motors among its candidates;
//! - missed: neither;
//! - wrong: a healthy motor named for 50 ms or more, unambiguously, at any time after the onset.
//!
//! Asserted: in hover with rpm, at the fractions rpm proves (25 % and 50 %: the ceiling
//! κ + margin is under ζ), no flight the vehicle survives (peak tilt under `FLYABLE_TILT_DEG`)
//! is wrong or missed. Issue 16 asks for more, and this table shows it does not hold yet
//! (docs/estimator.md, "Known limits"): at 7.5 m/s two rpm flights fail (3+8 at 25 % missed,
//! 3+4 at 50 % names motor 8); at 70 % the ceiling proves nothing and the pairs behave as
//! without rpm; and without rpm the closed loop names a single wrong motor for most
//! mixed-spin pairs.

#![allow(clippy::needless_range_loop)]

mod closed_loop_support;

use closed_loop_support::{fly, Flight, M};
use nfft::sim::FailureKind;

const AT_S: f64 = 6.0013;
const AFTER_S: f64 = 4.0;
const FRACTIONS: [f64; 3] = [0.25, 0.5, 0.7];
/// How long a wrong motor must stay named to count (the bridge confirms over 50 ms).
const CONFIRM_S: f64 = 0.05;
/// Beyond this the vehicle is departing: the pair takes more than the allocation can give.
const FLYABLE_TILT_DEG: f64 = 45.0;
/// rpm proves these losses (κ + margin < ζ).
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
    tilt_deg: f64,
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
    fly(&f, |r| {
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
                "{:.3} amb {} hold {} raw {:?} misfit est {:.2e}/{:.2e} truth {:.2e}/{:.2e}",
                r.t_s - AT_S,
                r.est.ambiguous,
                r.est.onset_hold,
                round(&r.est.eta_raw[..M]),
                r.misfit_estimate.0,
                r.misfit_estimate.1,
                r.misfit_truth.0,
                r.misfit_truth.1
            );
        }
        tilt = tilt.max(r.tilt_deg);
        let e = &r.est;
        for i in 0..M {
            let named = !e.ambiguous && e.eta_raw[i] < zeta;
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
        let ok = !e.ambiguous && (0..M).all(|i| (e.eta_raw[i] < zeta) == failed.contains(&i));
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
    let held = last_ok * 10 >= last_n * 9;
    let outcome = match (wrong, first_identified) {
        (Some((motor, after_s)), _) => Outcome::Wrong { motor, after_s },
        (None, Some(after_s)) if held => Outcome::Identified { after_s },
        _ if last_ambiguous * 2 >= last_n => Outcome::Ambiguous,
        _ => Outcome::Missed,
    };
    Cell {
        pair: (a, b),
        fraction,
        forward,
        rpm,
        outcome,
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
    // The table docs/estimator.md carries: one row per pair, one column per condition.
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
                        word(c.outcome)
                    })
                    .collect();
                row += &format!(" {} |", v.join(" / "));
            }
            println!("{row}");
        }
    }
    let count = |rpm: bool, f: &dyn Fn(Outcome) -> bool| {
        cells
            .iter()
            .filter(|c| c.rpm == rpm && f(c.outcome))
            .count()
    };
    for rpm in [true, false] {
        let mut times: Vec<f64> = cells
            .iter()
            .filter(|c| c.rpm == rpm)
            .filter_map(|c| match c.outcome {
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
            "{}: identified {}, ambiguous {}, missed {}, wrong {}; isolation median {:.3} s, worst {:.3} s; peak tilt {tilt:.1}°",
            if rpm { "rpm" } else { "no rpm" },
            times.len(),
            count(rpm, &|o| o == Outcome::Ambiguous),
            count(rpm, &|o| o == Outcome::Missed),
            count(rpm, &|o| matches!(o, Outcome::Wrong { .. })),
            times.get(times.len() / 2).copied().unwrap_or(f64::NAN),
            times.last().copied().unwrap_or(f64::NAN),
        );
    }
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
    // Most pairs at these fractions are flyable: the filter above cannot hide the table.
    let flyable = cells
        .iter()
        .filter(|c| c.rpm && !c.forward && PROVEN_BY_RPM.contains(&c.fraction))
        .filter(|c| c.tilt_deg < FLYABLE_TILT_DEG)
        .count();
    assert!(flyable >= 50, "only {flyable} of 56 flights flyable");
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
    println!("{:?} tilt {:.1}", c.outcome, c.tilt_deg);
}
