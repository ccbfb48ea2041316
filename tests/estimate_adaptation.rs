//! Neural-Fly's composite adaptation (eq. 26–27): the discrete filter against a fine-step
//! integration of the continuous equations, and Theorem 3's bound on P.

#![allow(clippy::needless_range_loop)]

mod estimate_support;

use estimate_support::Rng;
use nalgebra::{DMatrix, Vector3};
use nfft::estimate::config::NeuralFlyConfig;
use nfft::estimate::neural_fly::CompositeAdaptation;

const H: usize = 3;

fn features(t: f64) -> [f64; H] {
    [(1.3 * t).sin(), 0.7 * (0.4 * t).cos() + 0.2, 1.0]
}

fn cfg() -> NeuralFlyConfig {
    NeuralFlyConfig {
        lambda_per_s: 0.1,
        r: 0.5,
        q: 0.4,
        p0: 1.5,
        ..NeuralFlyConfig::default()
    }
}

/// Explicit Euler of eq. 26–27 with a fine step, one axis at a time (they share P).
fn continuous(
    t_end: f64,
    dt: f64,
    a_true: &[[f64; 3]; H],
    s: Vector3<f64>,
) -> ([[f64; 3]; H], [[f64; H]; H]) {
    let c = cfg();
    let mut a = [[0.0; 3]; H];
    let mut p = [[0.0; H]; H];
    for (i, row) in p.iter_mut().enumerate() {
        row[i] = c.p0;
    }
    let steps = (t_end / dt).round() as usize;
    for k in 0..steps {
        let t = k as f64 * dt;
        let phi = features(t);
        let pphi: Vec<f64> = (0..H)
            .map(|i| (0..H).map(|j| p[i][j] * phi[j]).sum())
            .collect();
        for ax in 0..3 {
            let y: f64 = (0..H).map(|i| phi[i] * a_true[i][ax]).sum();
            let pred: f64 = (0..H).map(|i| phi[i] * a[i][ax]).sum();
            for i in 0..H {
                a[i][ax] += dt
                    * (-c.lambda_per_s * a[i][ax] - pphi[i] * (pred - y) / c.r + pphi[i] * s[ax]);
            }
        }
        let mut dp = [[0.0; H]; H];
        for i in 0..H {
            for j in 0..H {
                dp[i][j] = -2.0 * c.lambda_per_s * p[i][j] + if i == j { c.q } else { 0.0 }
                    - pphi[i] * pphi[j] / c.r;
            }
        }
        for i in 0..H {
            for j in 0..H {
                p[i][j] += dt * dp[i][j];
            }
        }
    }
    (a, p)
}

fn discrete(t_end: f64, dt: f64, a_true: &[[f64; 3]; H], s: Vector3<f64>) -> CompositeAdaptation {
    let mut f = CompositeAdaptation::new(&cfg(), H);
    let steps = (t_end / dt).round() as usize;
    for k in 0..steps {
        // Sample the features at the middle of the step: the filter holds them over Δt.
        let t = (k as f64 + 0.5) * dt;
        let phi = features(t);
        let mut y = Vector3::zeros();
        for ax in 0..3 {
            y[ax] = (0..H).map(|i| phi[i] * a_true[i][ax]).sum();
        }
        f.update(dt, &phi, &y, &s);
    }
    f
}

#[test]
fn discrete_filter_follows_the_continuous_equations() {
    let a_true = [[2.0, -1.0, 0.5], [-0.5, 1.5, 3.0], [1.0, 0.0, -2.0]];
    for s in [Vector3::zeros(), Vector3::new(0.3, -0.2, 0.1)] {
        let (a_ref, p_ref) = continuous(4.0, 1e-5, &a_true, s);
        for (dt, tol) in [(0.02, 5e-3), (0.0025, 6e-4)] {
            let f = discrete(4.0, dt, &a_true, s);
            let a = f.weights();
            let p = f.covariance();
            let mut da = 0.0f64;
            let mut dp = 0.0f64;
            for i in 0..H {
                for ax in 0..3 {
                    da = da.max((a[i][ax] - a_ref[i][ax]).abs());
                }
                for j in 0..H {
                    dp = dp.max((p[i][j] - p_ref[i][j]).abs());
                }
            }
            println!("s {s:?}, Δt {dt}: max |â − â_cont| {da:.2e}, max |P − P_cont| {dp:.2e}");
            assert!(
                da <= tol && dp <= tol,
                "Δt {dt}: â off by {da}, P off by {dp}"
            );
        }
    }
}

#[test]
fn p_stays_below_q_over_two_lambda() {
    // Theorem 3: P(0) ≤ Q/(2λ) keeps P ≤ Q/(2λ), whatever φ does.
    let c = NeuralFlyConfig {
        lambda_per_s: 0.5,
        r: 0.1,
        q: 2.0,
        p0: 2.0,
        ..NeuralFlyConfig::default()
    };
    let h = 7;
    let mut f = CompositeAdaptation::new(&c, h);
    let bound = f.p_bound();
    assert_eq!(bound, 2.0);
    let mut rng = Rng::new(3);
    let mut max_eig = 0.0f64;
    let mut min_eig = f64::INFINITY;
    for k in 0..20_000 {
        // Long stretches of zero excitation (P grows towards the bound), then bursts.
        let on = (k / 2000) % 2 == 1;
        let mut phi = [0.0; 7];
        for v in phi.iter_mut() {
            *v = if on { 5.0 * rng.normal() } else { 0.0 };
        }
        let dt = 0.001 + 0.02 * rng.uniform();
        f.update(dt, &phi, &rng.vec3(1.0), &rng.vec3(0.1));
        let p = f.covariance();
        let m = DMatrix::from_fn(h, h, |i, j| p[i][j]);
        let eig = m.symmetric_eigenvalues();
        max_eig = max_eig.max(eig.max());
        min_eig = min_eig.min(eig.min());
    }
    println!("P eigenvalues stayed in [{min_eig:.3e}, {max_eig:.6}] against the bound {bound}");
    assert!(max_eig <= bound * (1.0 + 1e-12));
    assert!(min_eig > 0.0);
}
