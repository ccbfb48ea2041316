//! The continuous recursive law of eq. 13 and 15, the alternative to solving eq. 23.
//!
//!   Ṗ_η = ω_f P_η − P_η (γ G(η̄, ε) + U B0ᵀ W B0 U) P_η                    (13)
//!   η̄̇  = P_η U B0ᵀ W (y − B0 U η̄) − γ P_η G(η̄, ε) η̄                     (15)
//!   G_ii = (η̄_i + ω_f η̄_i² + ω_f ε) / (η̄_i² + ε)^{3/2}
//!
//! Integrated by explicit Euler with as many sub-steps as the stiffness needs. Departures, both
//! in docs/estimator.md: G is clipped at 0 (the paper's G is negative for some η̄ < 0, which would
//! make P_η grow without bound), and η̄ is projected onto [−1, 0] after each sub-step. The
//! paper itself notes this law does not enforce sparsity exactly (§III-A.2).

use nalgebra::Vector4;

use super::box_qp::Hessian;
use super::config::EffectivenessConfig;
use crate::model::MAX_MOTORS;

const MAX_SUBSTEPS: usize = 64;

pub struct ContinuousLaw {
    m: usize,
    omega_f: f64,
    gamma: f64,
    epsilon: f64,
    p0: f64,
    p: Hessian,
    info: Hessian,
    tmp: Hessian,
}

impl ContinuousLaw {
    pub fn new(cfg: &EffectivenessConfig, m: usize) -> Self {
        let mut law = ContinuousLaw {
            m,
            omega_f: cfg.forgetting_rate_per_s,
            gamma: cfg.continuous_l1_weight,
            epsilon: cfg.epsilon,
            p0: cfg.p0,
            p: [[0.0; MAX_MOTORS]; MAX_MOTORS],
            info: [[0.0; MAX_MOTORS]; MAX_MOTORS],
            tmp: [[0.0; MAX_MOTORS]; MAX_MOTORS],
        };
        law.reset();
        law
    }

    pub fn reset(&mut self) {
        self.p = [[0.0; MAX_MOTORS]; MAX_MOTORS];
        for i in 0..self.m {
            self.p[i][i] = self.p0;
        }
    }

    fn g_diag(&self, eb: f64) -> f64 {
        let d = eb * eb + self.epsilon;
        ((eb + self.omega_f * eb * eb + self.omega_f * self.epsilon) / (d * d.sqrt())).max(0.0)
    }

    /// Advances P_η and η̄ over `dt_s` with the residual `y` held.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        dt_s: f64,
        y: &Vector4<f64>,
        u: &[f64; MAX_MOTORS],
        wb0: &[[f64; 4]; MAX_MOTORS],
        g0: &Hessian,
        hi: &[f64; MAX_MOTORS],
        eta_bar: &mut [f64; MAX_MOTORS],
    ) {
        let m = self.m;
        // Information rate U B0ᵀ W B0 U, fixed over the step.
        for i in 0..m {
            for j in 0..m {
                self.info[i][j] = u[i] * u[j] * g0[i][j];
            }
        }
        let mut uby = [0.0; MAX_MOTORS];
        for i in 0..m {
            uby[i] = u[i] * (0..4).map(|r| wb0[i][r] * y[r]).sum::<f64>();
        }
        // Sub-steps: keep h·(largest rate) below 0.2.
        let p_norm = (0..m)
            .map(|i| (0..m).map(|j| self.p[i][j].abs()).sum::<f64>())
            .fold(0.0, f64::max);
        let info_norm = (0..m)
            .map(|i| (0..m).map(|j| self.info[i][j].abs()).sum::<f64>())
            .fold(0.0, f64::max);
        let g_max = self.gamma * self.omega_f / self.epsilon.sqrt();
        let rate = self.omega_f + p_norm * (info_norm + g_max);
        let n = ((dt_s * rate / 0.2).ceil() as usize).clamp(1, MAX_SUBSTEPS);
        let h = dt_s / n as f64;
        let mut grad = [0.0; MAX_MOTORS];
        let mut g = [0.0; MAX_MOTORS];
        for _ in 0..n {
            for i in 0..m {
                g[i] = self.g_diag(eta_bar[i]);
            }
            // η̄ direction: U B0ᵀ W (y − B0 U η̄) − γ G η̄, then times P.
            for i in 0..m {
                let model: f64 = (0..m).map(|j| self.info[i][j] * eta_bar[j]).sum();
                grad[i] = uby[i] - model - self.gamma * g[i] * eta_bar[i];
            }
            let mut next = [0.0; MAX_MOTORS];
            for i in 0..m {
                next[i] = eta_bar[i] + h * (0..m).map(|j| self.p[i][j] * grad[j]).sum::<f64>();
            }
            // P update: tmp = (γG + info + diag w) P, then P += h (ω_f P − P tmp).
            for i in 0..m {
                for j in 0..m {
                    let mut s = 0.0;
                    for k in 0..m {
                        let mut a = self.info[i][k];
                        if i == k {
                            a += self.gamma * g[i];
                        }
                        s += a * self.p[k][j];
                    }
                    self.tmp[i][j] = s;
                }
            }
            for i in 0..m {
                for j in i..m {
                    let ptp: f64 = (0..m).map(|k| self.p[i][k] * self.tmp[k][j]).sum();
                    let v = self.p[i][j] + h * (self.omega_f * self.p[i][j] - ptp);
                    self.p[i][j] = v;
                    self.p[j][i] = v;
                }
            }
            // The rpm ceiling bounds the law's state as it bounds eq. 23's box.
            for i in 0..m {
                eta_bar[i] = next[i].clamp(-1.0, hi[i].clamp(-1.0, 0.0));
            }
        }
        if self.p.iter().flatten().any(|v| !v.is_finite()) {
            self.reset();
        }
    }
}
