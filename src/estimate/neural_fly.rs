//! Neural-Fly's online adaptation of â (paper eq. 26–27), discretised exactly.
//!
//! The force model is F = φ(x)ᵀ a with a an h × 3 matrix (one column per force axis), i.e.
//! y = Φ â with Φ = blockdiag(φᵀ, φᵀ, φᵀ). With R = r·I₃, Q = q·I and P_a(0) = p0·I the three
//! axes decouple and share one h × h covariance P, so the filter keeps one P and three columns.
//!
//! Discretisation (docs/estimator.md): over a step Δt the continuous filter
//!   â̇ = −λâ − PΦᵀR⁻¹(Φâ − y) + PΦᵀs,   Ṗ = −2λP + Q − PΦᵀR⁻¹ΦP
//! is the Kalman–Bucy filter of the model ȧ = −λa + w (cov Q), y = Φa + v (intensity R), plus the
//! composite term. Its exact discrete counterpart is
//!   predict: â ← e^{−λΔt} â,  P ← e^{−2λΔt} P + Q (1 − e^{−2λΔt}) / (2λ)   (exact ZOH of eq. 27's
//!            first two terms),
//!   update:  sampled measurement noise R/Δt, gain K = Pφ / (φᵀPφ + r/Δt), Joseph form
//!            P ← (I − Kφᵀ) P (I − Kφᵀ)ᵀ + K (r/Δt) Kᵀ,
//!   composite: â ← â + Δt · P φ s.
//! The prediction never raises P above Q/(2λ) once it starts below, and the update only lowers
//! P, so Theorem 3's bound P ≤ Q/(2λ) holds at every step.

use nalgebra::Vector3;

use super::config::NeuralFlyConfig;

/// Largest h (number of basis functions, bias included) the filter takes.
pub const MAX_H: usize = 16;

pub struct CompositeAdaptation {
    h: usize,
    lambda: f64,
    r: f64,
    q: f64,
    p0: f64,
    p: [[f64; MAX_H]; MAX_H],
    /// a[k][axis]
    a: [[f64; 3]; MAX_H],
    /// What â starts from and what −λâ forgets towards (zero in the paper; see set_prior).
    prior: [[f64; 3]; MAX_H],
    tmp: [[f64; MAX_H]; MAX_H],
}

impl CompositeAdaptation {
    /// `h` basis functions; configuration already validated (p0 ≤ q/(2λ)).
    pub fn new(cfg: &NeuralFlyConfig, h: usize) -> Self {
        let mut f = CompositeAdaptation {
            h: h.clamp(1, MAX_H),
            lambda: cfg.lambda_per_s,
            r: cfg.r,
            q: cfg.q,
            p0: cfg.p0.min(cfg.q / (2.0 * cfg.lambda_per_s)),
            p: [[0.0; MAX_H]; MAX_H],
            a: [[0.0; 3]; MAX_H],
            prior: [[0.0; 3]; MAX_H],
            tmp: [[0.0; MAX_H]; MAX_H],
        };
        f.reset();
        f
    }

    pub fn h(&self) -> usize {
        self.h
    }

    pub fn reset(&mut self) {
        self.p = [[0.0; MAX_H]; MAX_H];
        for i in 0..self.h {
            self.p[i][i] = self.p0;
        }
        self.a = self.prior;
    }

    /// Sets the prior â and restarts from it. The paper's −λâ forgets towards 0, which suits a
    /// DAIML-trained φ whose â is small; an analytic basis needs its physical drag coefficients
    /// as the point to forget towards (docs/estimator.md).
    pub fn set_prior(&mut self, prior: &[[f64; 3]]) {
        let n = prior.len().min(self.h);
        self.prior = [[0.0; 3]; MAX_H];
        self.prior[..n].copy_from_slice(&prior[..n]);
        self.reset();
    }

    /// Theorem 3's bound on P's eigenvalues.
    pub fn p_bound(&self) -> f64 {
        self.q / (2.0 * self.lambda)
    }

    pub fn covariance(&self) -> &[[f64; MAX_H]; MAX_H] {
        &self.p
    }

    pub fn weights(&self) -> &[[f64; 3]; MAX_H] {
        &self.a
    }

    /// φᵀâ for features `phi` (length h).
    pub fn predict(&self, phi: &[f64]) -> Vector3<f64> {
        let mut f = Vector3::zeros();
        for k in 0..self.h {
            for ax in 0..3 {
                f[ax] += phi[k] * self.a[k][ax];
            }
        }
        f
    }

    /// One step with features `phi`, measured residual force `y` and composite error `s`
    /// (both in the frame φ predicts in). Returns the prediction after the step.
    pub fn update(
        &mut self,
        dt_s: f64,
        phi: &[f64],
        y: &Vector3<f64>,
        s: &Vector3<f64>,
    ) -> Vector3<f64> {
        let h = self.h;
        // Predict (exact ZOH).
        let decay = (-self.lambda * dt_s).exp();
        let decay2 = decay * decay;
        let q_gain = self.q * (1.0 - decay2) / (2.0 * self.lambda);
        for i in 0..h {
            for ax in 0..3 {
                self.a[i][ax] = self.prior[i][ax] + decay * (self.a[i][ax] - self.prior[i][ax]);
            }
            for j in 0..h {
                self.p[i][j] *= decay2;
            }
            self.p[i][i] += q_gain;
        }
        // Measurement update, one shared gain for the three axes.
        let r_d = self.r / dt_s;
        let mut pphi = [0.0; MAX_H];
        for i in 0..h {
            pphi[i] = (0..h).map(|j| self.p[i][j] * phi[j]).sum();
        }
        let s_inn = (0..h).map(|i| phi[i] * pphi[i]).sum::<f64>() + r_d;
        let mut k = [0.0; MAX_H];
        for i in 0..h {
            k[i] = pphi[i] / s_inn;
        }
        let pred = self.predict(phi);
        for i in 0..h {
            for ax in 0..3 {
                self.a[i][ax] += k[i] * (y[ax] - pred[ax]);
            }
        }
        // Joseph form: P ← (I − kφᵀ) P (I − kφᵀ)ᵀ + k r_d kᵀ.
        for i in 0..h {
            for j in 0..h {
                // tmp = (I − kφᵀ) P, row i: P[i][j] − k_i (φᵀP)_j = P[i][j] − k_i pphi_j (P symmetric)
                self.tmp[i][j] = self.p[i][j] - k[i] * pphi[j];
            }
        }
        let mut tphi = [0.0; MAX_H];
        for i in 0..h {
            tphi[i] = (0..h).map(|j| self.tmp[i][j] * phi[j]).sum();
        }
        for i in 0..h {
            for j in i..h {
                let v = self.tmp[i][j] - tphi[i] * k[j] + k[i] * r_d * k[j];
                self.p[i][j] = v;
                self.p[j][i] = v;
            }
        }
        // Composite term P φ s (eq. 26's last term), with the updated P.
        for i in 0..h {
            let ps: f64 = (0..h).map(|j| self.p[i][j] * phi[j]).sum();
            for ax in 0..3 {
                self.a[i][ax] += dt_s * ps * s[ax];
            }
        }
        debug_assert!((0..h).all(|i| (0..h).all(|j| (self.p[i][j] - self.p[j][i]).abs() < 1e-9)));
        self.predict(phi)
    }

    pub fn is_finite(&self) -> bool {
        self.p.iter().flatten().all(|v| v.is_finite())
            && self.a.iter().flatten().all(|v| v.is_finite())
    }
}
