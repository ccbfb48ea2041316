//! Least-squares sums of a fault model whose column i is A_i + s_i·D_i, kept in parts so
//! that they can be put together for any s.
//!
//! D_i is rotor i's drag (estimate/rotor_drag.rs), and s_i how much of it goes with the lost
//! thrust per unit lost: drag goes as √T, so s_i = 1/(1 + √η_i) between η_i and 1, which
//! depends on the loss the sums themselves are solved for. Summed with the s of each sample's
//! own time, the samples from before a motor was suspected would keep the s of a healthy
//! motor (½) after the estimate had found it dead (1): the campaign's motor 8 dead at
//! 10 m/s was then named as motors 3 and 4. Kept apart, every sample is re-weighed with the
//! current s.
//!
//! With U = diag(u) and row weights W, the parts are
//!   AA = Σ UAᵀWAU, AD = Σ UAᵀWDU, DD = Σ UDᵀWDU, yA = Σ UAᵀWy, yD = Σ UDᵀWy,
//! and M(s) = AA + AD·S + S·ADᵀ + S·DD·S, b(s) = yA + S·yD with S = diag(s).

use nalgebra::Vector4;

use super::box_qp::Hessian;
use crate::model::MAX_MOTORS;

#[derive(Clone, Copy)]
pub struct SplitSums {
    aa: Hessian,
    ad: Hessian,
    dd: Hessian,
    ya: [f64; MAX_MOTORS],
    yd: [f64; MAX_MOTORS],
}

impl Default for SplitSums {
    fn default() -> Self {
        SplitSums {
            aa: [[0.0; MAX_MOTORS]; MAX_MOTORS],
            ad: [[0.0; MAX_MOTORS]; MAX_MOTORS],
            dd: [[0.0; MAX_MOTORS]; MAX_MOTORS],
            ya: [0.0; MAX_MOTORS],
            yd: [0.0; MAX_MOTORS],
        }
    }
}

/// One sample of the model: its columns, row weights, commands and residual.
pub struct SplitSample<'a> {
    pub a: &'a [[f64; 4]; MAX_MOTORS],
    pub d: &'a [[f64; 4]; MAX_MOTORS],
    pub w: &'a [f64; 4],
    pub u: &'a [f64; MAX_MOTORS],
    pub y: &'a Vector4<f64>,
    /// Whether any D_i is non-zero: without, the D parts stay 0 and cost nothing.
    pub has_d: bool,
}

impl SplitSums {
    /// Forgets by `decay` and adds one sample of weight `dt_s`.
    pub fn add(&mut self, decay: f64, dt_s: f64, m: usize, s: &SplitSample) {
        let dot =
            |p: &[f64; 4], q: &[f64; 4]| -> f64 { (0..4).map(|r| s.w[r] * p[r] * q[r]).sum() };
        let wy = |p: &[f64; 4]| -> f64 { (0..4).map(|r| s.w[r] * p[r] * s.y[r]).sum() };
        // Without drag the D parts only forget: their products would all be 0.
        for i in 0..m {
            let ui = dt_s * s.u[i];
            self.ya[i] = decay * self.ya[i] + ui * wy(&s.a[i]);
            let yd = if s.has_d { ui * wy(&s.d[i]) } else { 0.0 };
            self.yd[i] = decay * self.yd[i] + yd;
            for j in 0..m {
                let uu = ui * s.u[j];
                self.aa[i][j] = decay * self.aa[i][j] + uu * dot(&s.a[i], &s.a[j]);
                if s.has_d {
                    self.ad[i][j] = decay * self.ad[i][j] + uu * dot(&s.a[i], &s.d[j]);
                    self.dd[i][j] = decay * self.dd[i][j] + uu * dot(&s.d[i], &s.d[j]);
                } else {
                    self.ad[i][j] *= decay;
                    self.dd[i][j] *= decay;
                }
            }
        }
    }

    /// M(s) and b(s).
    pub fn assemble(
        &self,
        m: usize,
        s: &[f64; MAX_MOTORS],
        mm: &mut Hessian,
        b: &mut [f64; MAX_MOTORS],
    ) {
        for i in 0..m {
            b[i] = self.ya[i] + s[i] * self.yd[i];
            for j in 0..m {
                mm[i][j] = self.aa[i][j]
                    + self.ad[i][j] * s[j]
                    + s[i] * self.ad[j][i]
                    + s[i] * s[j] * self.dd[i][j];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_parts_give_the_sums_of_the_columns_with_any_drag_share() {
        let m = 3;
        let mut a = [[0.0; 4]; MAX_MOTORS];
        let mut d = [[0.0; 4]; MAX_MOTORS];
        for i in 0..m {
            for r in 0..4 {
                a[i][r] = 1.0 + (i * 4 + r) as f64 * 0.37;
                d[i][r] = ((i + 2 * r) as f64 * 0.91).sin();
            }
        }
        let w = [0.15, 4.0, 4.0, 40.0];
        let mut s = [0.0; MAX_MOTORS];
        s[..m].copy_from_slice(&[0.5, 0.8, 1.0]);
        let mut split = SplitSums::default();
        let mut direct_m = [[0.0; MAX_MOTORS]; MAX_MOTORS];
        let mut direct_b = [0.0; MAX_MOTORS];
        let decay = 0.97;
        for k in 0..5 {
            let mut u = [0.0; MAX_MOTORS];
            for i in 0..m {
                u[i] = 0.3 + 0.1 * ((k + i) % 3) as f64;
            }
            let y = Vector4::new(1.0 - k as f64, 0.2 * k as f64, -0.3, 0.05);
            split.add(
                decay,
                0.0025,
                m,
                &SplitSample {
                    a: &a,
                    d: &d,
                    w: &w,
                    u: &u,
                    y: &y,
                    has_d: true,
                },
            );
            let col = |i: usize, r: usize| a[i][r] + s[i] * d[i][r];
            for i in 0..m {
                let wy: f64 = (0..4).map(|r| w[r] * col(i, r) * y[r]).sum();
                direct_b[i] = decay * direct_b[i] + 0.0025 * u[i] * wy;
                for j in 0..m {
                    let g: f64 = (0..4).map(|r| w[r] * col(i, r) * col(j, r)).sum();
                    direct_m[i][j] = decay * direct_m[i][j] + 0.0025 * u[i] * u[j] * g;
                }
            }
        }
        let (mut mm, mut b) = ([[0.0; MAX_MOTORS]; MAX_MOTORS], [0.0; MAX_MOTORS]);
        split.assemble(m, &s, &mut mm, &mut b);
        for i in 0..m {
            assert!((b[i] - direct_b[i]).abs() < 1e-12 * direct_b[i].abs().max(1.0));
            for j in 0..m {
                assert!((mm[i][j] - direct_m[i][j]).abs() < 1e-12 * direct_m[i][j].abs().max(1.0));
            }
        }
    }
}
