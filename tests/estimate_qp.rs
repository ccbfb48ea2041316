//! The exact eq. 23 solver (box-constrained active set) against clarabel, on random problems and
//! on the very problems the estimator poses during a failure.

#![allow(clippy::needless_range_loop)]

mod estimate_support;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use estimate_support::{config, vehicle, Flight, Rng, Scenario, M};
use nfft::estimate::box_qp::{self, Hessian, MAX_N};
use nfft::estimate::{Estimator, Sample};

/// clarabel's answer to min ½xᵀHx + gᵀx on [lo, hi].
fn clarabel_box_qp(n: usize, h: &Hessian, g: &[f64], lo: &[f64], hi: &[f64]) -> Vec<f64> {
    let (mut ri, mut ci, mut v) = (Vec::new(), Vec::new(), Vec::new());
    for j in 0..n {
        for i in 0..=j {
            ri.push(i);
            ci.push(j);
            v.push(h[i][j]);
        }
    }
    let p = CscMatrix::new_from_triplets(n, n, ri, ci, v);
    // x ≤ hi and −x ≤ −lo, as Ax + s = b with s ≥ 0.
    let (mut ri, mut ci, mut v) = (Vec::new(), Vec::new(), Vec::new());
    let mut b = Vec::new();
    for i in 0..n {
        ri.push(i);
        ci.push(i);
        v.push(1.0);
        b.push(hi[i]);
    }
    for i in 0..n {
        ri.push(n + i);
        ci.push(i);
        v.push(-1.0);
        b.push(-lo[i]);
    }
    let a = CscMatrix::new_from_triplets(2 * n, n, ri, ci, v);
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .tol_ktratio(1e-10)
        .max_iter(200)
        .build()
        .unwrap();
    let cones = [NonnegativeConeT(2 * n)];
    let mut solver = DefaultSolver::new(&p, &g[..n], &a, &b, &cones, settings).unwrap();
    solver.solve();
    assert!(
        matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ),
        "clarabel: {:?}",
        solver.solution.status
    );
    solver.solution.x.clone()
}

/// Largest violation of the box-QP optimality conditions (projected gradient).
fn kkt_violation(n: usize, h: &Hessian, g: &[f64], lo: &[f64], hi: &[f64], x: &[f64]) -> f64 {
    (0..n)
        .map(|i| {
            let gi = g[i] + (0..n).map(|j| h[i][j] * x[j]).sum::<f64>();
            if x[i] <= lo[i] {
                (-gi).max(0.0)
            } else if x[i] >= hi[i] {
                gi.max(0.0)
            } else {
                gi.abs()
            }
        })
        .fold(0.0, f64::max)
}

#[test]
fn active_set_matches_clarabel_on_random_box_qps() {
    let mut rng = Rng::new(42);
    let mut worst = 0.0f64;
    for case in 0..300 {
        let n = 1 + case % MAX_N;
        // H = LLᵀ + δI with L random n × r, r < n half the time (near-singular, like eq. 23's sums).
        let r = if case % 2 == 0 { n } else { 1 + n / 3 };
        let mut l = vec![vec![0.0; r]; n];
        for row in l.iter_mut() {
            for v in row.iter_mut() {
                *v = rng.normal();
            }
        }
        let mut h = [[0.0; MAX_N]; MAX_N];
        for i in 0..n {
            for j in 0..n {
                h[i][j] = (0..r).map(|k| l[i][k] * l[j][k]).sum();
            }
            h[i][i] += 1e-3;
        }
        let g: Vec<f64> = (0..n).map(|_| 3.0 * rng.normal()).collect();
        let lo = vec![-1.0; n];
        let hi = vec![0.0; n];
        let mut x = vec![0.0; n];
        box_qp::solve(n, &h, &g, &lo, &hi, &mut x).unwrap();
        let reference = clarabel_box_qp(n, &h, &g, &lo, &hi);
        let diff = (0..n)
            .map(|i| (x[i] - reference[i]).abs())
            .fold(0.0, f64::max);
        worst = worst.max(diff);
        assert!(diff <= 1e-6, "case {case} (n {n}): differs from clarabel by {diff}\nours {x:?}\nclarabel {reference:?}");
        assert!(kkt_violation(n, &h, &g, &lo, &hi, &x) <= 1e-9);
    }
    println!("300 random box QPs: largest difference from clarabel {worst:.2e}");
}

#[test]
fn estimator_problems_during_a_failure_match_clarabel() {
    let sc = Scenario::hover(9).with_failure(4.0, 3, 0.0);
    let mut est = Estimator::new(vehicle(), config()).unwrap();
    let mut checked = 0;
    let mut worst = 0.0f64;
    let mut k = 0;
    for e in Flight::new(sc) {
        est.update(&e.sample);
        if !matches!(e.sample, Sample::Imu(_)) || e.t_s < 3.0 {
            continue;
        }
        k += 1;
        if k % 25 != 0 {
            continue;
        }
        let (n, h, g, x) = est.effectiveness().last_problem();
        assert_eq!(n, M);
        let lo = vec![-1.0; n];
        let hi = vec![0.0; n];
        let reference = clarabel_box_qp(n, h, &g[..n], &lo, &hi);
        let diff = (0..n)
            .map(|i| (x[i] - reference[i]).abs())
            .fold(0.0, f64::max);
        worst = worst.max(diff);
        assert!(
            diff <= 1e-6,
            "t {:.3} s: differs from clarabel by {diff}\nours {:?}\nclarabel {reference:?}",
            e.t_s,
            &x[..n]
        );
        checked += 1;
    }
    println!("{checked} estimator QPs: largest difference from clarabel {worst:.2e}");
    assert!(checked > 50);
}
