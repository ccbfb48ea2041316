//! Wind: a steady NED vector plus seeded first-order Gauss–Markov turbulence on each axis.

use nalgebra::Vector3;

use super::rng::Rng;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WindConfig {
    pub steady_ned_mps: Vector3<f64>,
    /// Standard deviation of the turbulence on each axis, m/s.
    pub turbulence_std_mps: f64,
    /// Correlation time of the turbulence, s.
    pub turbulence_tau_s: f64,
}

impl Default for WindConfig {
    fn default() -> Self {
        WindConfig {
            steady_ned_mps: Vector3::zeros(),
            turbulence_std_mps: 0.0,
            turbulence_tau_s: 2.0,
        }
    }
}

#[derive(Clone, Debug)]
pub struct Wind {
    cfg: WindConfig,
    gust: Vector3<f64>,
}

impl Wind {
    pub fn new(cfg: WindConfig) -> Wind {
        Wind {
            cfg,
            gust: Vector3::zeros(),
        }
    }

    /// Advances the turbulence by `dt_s` and returns the wind now, NED m/s.
    pub fn step(&mut self, dt_s: f64, rng: &mut Rng) -> Vector3<f64> {
        if self.cfg.turbulence_std_mps > 0.0 {
            let tau = self.cfg.turbulence_tau_s.max(1e-3);
            let a = (-dt_s / tau).exp();
            let b = self.cfg.turbulence_std_mps * (1.0 - a * a).sqrt();
            for k in 0..3 {
                self.gust[k] = a * self.gust[k] + b * rng.normal();
            }
        }
        self.now()
    }

    pub fn now(&self) -> Vector3<f64> {
        self.cfg.steady_ned_mps + self.gust
    }
}
