//! Open-loop acceptance of the NFFT estimator on the seeded synthetic generator
//! (tests/estimate_support): isolation times, partial failure, recovery, false identification,
//! double failures. Simulated time, so the numbers are deterministic.

#![allow(clippy::needless_range_loop)]

mod estimate_support;

use estimate_support::{config, vehicle, Flight, Scenario, M};
use nfft::estimate::{Estimate, Estimator, EstimatorConfig, Sample, Status};

pub struct Outcome {
    /// Seconds from the first failure until exactly the failed set is identified.
    pub isolation_s: Option<f64>,
    /// Whether the identification still holds at the end of the run.
    pub held_at_end: bool,
    /// Updates (before the first failure) where some motor was shaped below 1.
    pub false_before_failure: usize,
    pub last: Estimate,
    /// η̂ (raw) of each motor at given probe times.
    pub probes: Vec<(f64, [f64; 12])>,
}

fn identified(e: &Estimate, failed: &[usize]) -> bool {
    (0..M).all(|i| {
        if failed.contains(&i) {
            e.eta[i] <= 0.0
        } else {
            e.eta[i] >= 1.0
        }
    })
}

pub fn run(sc: Scenario, cfg: EstimatorConfig, probes_s: &[f64]) -> Outcome {
    let failed: Vec<usize> = sc
        .failures
        .iter()
        .filter(|f| f.eta == 0.0)
        .map(|f| f.motor)
        .collect();
    let t_fail = sc
        .failures
        .iter()
        .map(|f| f.time_s)
        .fold(f64::INFINITY, f64::min);
    let mut est = Estimator::new(vehicle(), cfg).expect("estimator");
    let mut out = Outcome {
        isolation_s: None,
        held_at_end: false,
        false_before_failure: 0,
        last: *est.last(),
        probes: Vec::new(),
    };
    let mut next_probe = 0;
    for e in Flight::new(sc) {
        let is_imu = matches!(e.sample, Sample::Imu(_));
        let r = est.update(&e.sample);
        if !is_imu {
            continue;
        }
        assert!(
            !matches!(r.status, Status::Reset(_)),
            "reset at {}: {:?}",
            e.t_s,
            r.status
        );
        if e.t_s < t_fail {
            if r.eta[..M].iter().any(|&x| x < 1.0) {
                if out.false_before_failure == 0 {
                    println!(
                        "first false identification at {:.3} s: η̂ {:.2?} y {:.2?}",
                        e.t_s,
                        &r.eta_raw[..M],
                        r.residual_wrench.as_slice()
                    );
                }
                out.false_before_failure += 1;
            }
        } else if out.isolation_s.is_none() && !failed.is_empty() && identified(&r, &failed) {
            out.isolation_s = Some(e.t_s - t_fail);
        }
        while next_probe < probes_s.len() && e.t_s >= probes_s[next_probe] {
            out.probes.push((e.t_s, r.eta_raw));
            next_probe += 1;
        }
        out.last = r;
    }
    out.held_at_end = !failed.is_empty() && identified(&out.last, &failed);
    out
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn isolation_table(make: fn(u64) -> Scenario, rpm: bool) -> Vec<f64> {
    let mut times = Vec::new();
    for motor in 0..M {
        // Off the telemetry grid, so that no stream sees the failure at the instant it happens.
        let mut sc = make(100 + motor as u64).with_failure(6.0013, motor, 0.0);
        sc.duration_s = 8.5;
        sc.rpm = rpm;
        let o = run(sc, config(), &[]);
        assert_eq!(
            o.false_before_failure,
            0,
            "motor {}: false identification before the failure",
            motor + 1
        );
        let t = o.isolation_s.unwrap_or_else(|| {
            panic!(
                "motor {} never isolated; last η̂ {:?}",
                motor + 1,
                &o.last.eta_raw[..M]
            )
        });
        assert!(
            o.held_at_end,
            "motor {}: identification lost by the end; η̂ {:?}",
            motor + 1,
            &o.last.eta_raw[..M]
        );
        println!("motor {}: isolated in {:.3} s", motor + 1, t);
        times.push(t);
    }
    times
}

#[test]
fn single_failures_in_hover_are_isolated_fast() {
    let mut t = isolation_table(Scenario::hover, false);
    let worst = t.iter().cloned().fold(0.0, f64::max);
    let med = median(&mut t);
    println!("hover: median {med:.3} s, worst {worst:.3} s");
    assert!(med <= 0.5 && worst <= 1.0, "median {med} worst {worst}");
}

#[test]
fn single_failures_in_forward_flight_with_wind_are_isolated_fast() {
    let mut t = isolation_table(Scenario::forward, false);
    let worst = t.iter().cloned().fold(0.0, f64::max);
    let med = median(&mut t);
    println!("forward 7.5 m/s: median {med:.3} s, worst {worst:.3} s");
    assert!(med <= 0.5 && worst <= 1.0, "median {med} worst {worst}");
}

#[test]
fn rpm_telemetry_isolates_within_a_tenth_of_a_second() {
    for make in [Scenario::hover as fn(u64) -> Scenario, Scenario::forward] {
        let mut t = isolation_table(make, true);
        let worst = t.iter().cloned().fold(0.0, f64::max);
        let med = median(&mut t);
        println!("with rpm: median {med:.3} s, worst {worst:.3} s");
        assert!(worst <= 0.1, "worst {worst}");
    }
}

fn partial_failure(make: fn(u64) -> Scenario, name: &str) {
    for motor in [0, 2, 5] {
        let mut sc = make(300 + motor as u64).with_failure(6.0, motor, 0.5);
        sc.duration_s = 8.5;
        let o = run(sc, config(), &[8.0]);
        let (t, eta) = o.probes[0];
        println!(
            "{name}: motor {} at η = 0.5: η̂ {:.3} at {:.2} s after the failure; others min {:.3}",
            motor + 1,
            eta[motor],
            t - 6.0,
            (0..M)
                .filter(|&i| i != motor)
                .map(|i| eta[i])
                .fold(1.0, f64::min)
        );
        assert!(
            (eta[motor] - 0.5).abs() <= 0.15,
            "{name} motor {}: η̂ {}",
            motor + 1,
            eta[motor]
        );
        assert!(
            (0..M).filter(|&i| i != motor).all(|i| o.last.eta[i] >= 1.0),
            "{name}: a healthy motor was flagged: {:?}",
            &o.last.eta[..M]
        );
    }
}

#[test]
fn partial_failure_in_hover_is_estimated_within_0_15_after_2_s() {
    partial_failure(Scenario::hover, "hover");
}

#[test]
fn partial_failure_in_forward_flight_is_estimated_within_0_15_after_2_s() {
    partial_failure(Scenario::forward, "forward");
}

#[test]
fn recovered_motor_returns_above_zeta_within_2_s() {
    for motor in 0..M {
        let mut sc = Scenario::hover(400 + motor as u64).with_failure(5.0, motor, 0.0);
        sc.failures[0].recover_s = Some(7.0);
        sc.duration_s = 9.5;
        let mut est = Estimator::new(vehicle(), config()).unwrap();
        let mut failed_seen = false;
        let mut back_at = None;
        for e in Flight::new(sc) {
            let r = est.update(&e.sample);
            if !matches!(e.sample, Sample::Imu(_)) {
                continue;
            }
            if e.t_s < 7.0 && r.eta[motor] <= 0.0 {
                failed_seen = true;
            }
            if e.t_s >= 7.0 && back_at.is_none() && (0..M).all(|i| r.eta[i] >= 1.0) {
                back_at = Some(e.t_s - 7.0);
            }
        }
        assert!(failed_seen, "motor {} was never identified", motor + 1);
        let t = back_at.unwrap_or_else(|| panic!("motor {} never came back", motor + 1));
        println!(
            "motor {}: back above ζ {:.3} s after recovery",
            motor + 1,
            t
        );
        assert!(t <= 2.0);
    }
}

#[test]
fn no_false_identification_in_ten_minutes_of_aggressive_flight_with_gusts() {
    let mut sc = Scenario::forward(7);
    sc.duration_s = 600.0;
    sc.cruise_ned_mps = nalgebra::Vector3::zeros();
    sc.manoeuvre_mps = 6.0;
    sc.accel_limit_mps2 = 5.0;
    sc.gust_mps = 1.5;
    let mut est = Estimator::new(vehicle(), config()).unwrap();
    let (mut updates, mut false_ids, mut max_tilt, mut min_raw) = (0usize, 0usize, 0.0f64, 1.0f64);
    let mut flight = Flight::new(sc);
    while let Some(e) = flight.next() {
        let r = est.update(&e.sample);
        if matches!(e.sample, Sample::Imu(_)) {
            updates += 1;
            max_tilt = max_tilt.max(flight.tilt_deg());
            min_raw = r.eta_raw[..M].iter().cloned().fold(min_raw, f64::min);
            if r.eta[..M].iter().any(|&x| x < 1.0) {
                if false_ids == 0 {
                    println!(
                        "first false identification at {:.2} s: η̂ {:.2?}",
                        e.t_s,
                        &r.eta_raw[..M]
                    );
                }
                false_ids += 1;
            }
        }
    }
    println!("{updates} updates over 600 s, peak tilt {max_tilt:.1}°, lowest raw η̂ {min_raw:.3}, false identifications {false_ids}");
    assert!(
        max_tilt > 20.0,
        "the flight was not aggressive: peak tilt {max_tilt}"
    );
    assert_eq!(false_ids, 0);
}

/// Angle of each motor clockwise from the nose, degrees (ArduPilot plus-octa order).
const ANGLE_DEG: [f64; M] = [0.0, 180.0, 45.0, 135.0, -45.0, -135.0, -90.0, 90.0];

fn separation_deg(a: usize, b: usize) -> f64 {
    let d = (ANGLE_DEG[a] - ANGLE_DEG[b]).rem_euclid(360.0);
    d.min(360.0 - d)
}

#[test]
fn double_failures_of_neighbouring_rotors_are_both_identified() {
    // Every pair 45° or 90° apart (16 of the 28). Left out, and measured in `survey_pairs`:
    // opposite rotors of one spin (1+2, 7+8, 3+6, 4+5), whose loss in steady hover gives the
    // same residual as losing the other opposite pair of that spin, so no estimator can tell
    // them apart without excitation; and pairs 135° apart, a known gap (see docs/estimator.md).
    let mut worst = 0.0f64;
    for a in 0..M {
        for b in a + 1..M {
            if separation_deg(a, b) > 90.0 {
                continue;
            }
            let mut sc = Scenario::hover(600 + (a * 8 + b) as u64)
                .with_failure(6.0013, a, 0.0)
                .with_failure(6.0013, b, 0.0);
            sc.duration_s = 8.0;
            let o = run(sc, config(), &[]);
            let t = o.isolation_s.unwrap_or_else(|| {
                panic!(
                    "motors {} and {} never isolated; η̂ {:?}",
                    a + 1,
                    b + 1,
                    &o.last.eta_raw[..M]
                )
            });
            // Held-to-the-end is not asserted here: this generator flies the nominal
            // pseudo-inverse mixer throughout, which a double failure drives into saturation.
            // estimate_closed_loop re-allocates, as NFFT does, and is the acceptance test.
            println!(
                "motors {} + {}: isolated in {:.3} s, still identified at the end: {}",
                a + 1,
                b + 1,
                t,
                o.held_at_end
            );
            worst = worst.max(t);
        }
    }
    println!("double failures: worst {worst:.3} s");
    assert!(worst <= 1.0, "worst {worst}");
}

#[test]
fn continuous_law_identifies_single_failures_in_hover() {
    // Eq. 13 and 15 instead of solving eq. 23: the paper's alternative. It does not enforce
    // sparsity exactly (§III-A.2), so it is slower than the exact solve.
    let mut times = Vec::new();
    for motor in [0, 2, 3, 6] {
        let mut sc = Scenario::hover(700 + motor as u64).with_failure(6.0013, motor, 0.0);
        sc.duration_s = 9.0;
        let mut cfg = config();
        cfg.effectiveness.method = nfft::estimate::config::EffectivenessMethod::Continuous;
        let o = run(sc, cfg, &[]);
        assert_eq!(o.false_before_failure, 0, "motor {}", motor + 1);
        let t = o.isolation_s.unwrap_or_else(|| {
            panic!(
                "motor {} never isolated; η̂ {:?}",
                motor + 1,
                &o.last.eta_raw[..M]
            )
        });
        println!(
            "continuous law, motor {}: isolated in {:.3} s",
            motor + 1,
            t
        );
        assert!(
            o.held_at_end,
            "motor {}: lost by the end; η̂ {:?}",
            motor + 1,
            &o.last.eta_raw[..M]
        );
        times.push(t);
    }
    assert!(times.iter().all(|&t| t <= 1.0), "{times:?}");
}
