//! What the thrust row of the residual really knows: the collective thrust calibrated in
//! healthy flight, and each row's measured noise.
//!
//! Without rpm, some double failures differ only in how much thrust they take (docs/estimator.md,
//! "Identifiability without rpm"). The ℓ1 program cannot use that: it trusts the thrust row
//! least (`row_weights`), and its prior prefers the explanation with less lost thrust. So the
//! thrust row is calibrated here, its noise measured against the moment rows', and the
//! ambiguity test (effectiveness.rs) lets it decide between explanations when its evidence,
//! weighted by that noise, is decisive.

use nalgebra::Vector4;

use super::config::ThrustRowConfig;

/// The bounds of the calibration: further off, the vehicle file is wrong, not the calibration.
pub const SCALE_RANGE: (f64, f64) = (0.8, 1.25);

/// Below this fraction of the hover collective the ratio says nothing (on the ground, landing).
const MIN_COLLECTIVE_FRACTION: f64 = 0.3;

/// Mean squares under these are the replay of a noiseless simulation; they would divide by ~0.
const MEAN_SQUARE_FLOOR: [f64; 4] = [1e-6, 1e-8, 1e-8, 1e-10];

pub struct ThrustRow {
    cfg: ThrustRowConfig,
    hover_thrust_n: f64,
    scale: f64,
    /// Mean square of each residual row [thrust N², roll, pitch, yaw (N·m)²] in healthy flight.
    mean_square: [f64; 4],
    /// Healthy flight seen so far, s: the noise is measured after `noise_time_s` of it.
    learnt_s: f64,
}

impl ThrustRow {
    pub fn new(cfg: ThrustRowConfig, hover_thrust_n: f64) -> Self {
        ThrustRow {
            cfg,
            hover_thrust_n,
            scale: 1.0,
            mean_square: [0.0; 4],
            learnt_s: 0.0,
        }
    }

    pub fn reset(&mut self) {
        self.scale = 1.0;
        self.mean_square = [0.0; 4];
        self.learnt_s = 0.0;
    }

    /// The collective thrust the vehicle really makes per unit of what B0 predicts.
    pub fn scale(&self) -> f64 {
        if self.cfg.enabled {
            self.scale
        } else {
            1.0
        }
    }

    /// Learns from one update of healthy flight: `left` is the residual the whole model leaves
    /// (fault model and φâ included), `collective_n` the thrust B0 predicts (unscaled). Only
    /// called when nothing is suspected: a calibration that learnt during a failure would
    /// learn the failure.
    pub fn learn(&mut self, dt_s: f64, left: &Vector4<f64>, collective_n: f64) {
        if !self.cfg.enabled || !(dt_s > 0.0) || !left.iter().all(|v| v.is_finite()) {
            return;
        }
        if collective_n.is_finite() && collective_n > MIN_COLLECTIVE_FRACTION * self.hover_thrust_n
        {
            // A regression of what is left on the collective: it follows whatever φâ's constant
            // part leaves over, and only a thrust error that grows with the collective stays
            // in it (a wrong mass or thrust curve).
            let k = (dt_s / self.cfg.calibration_time_s).min(1.0);
            self.scale =
                (self.scale + k * left[0] / collective_n).clamp(SCALE_RANGE.0, SCALE_RANGE.1);
        }
        let k = (dt_s / self.cfg.noise_time_s).min(1.0);
        // Clipped at the onset band once measured: the first samples of a failure arrive
        // before the hold does, and one 3 N sample would triple the thrust row's RMS.
        let band = self.noise().map(|s| s.map(|v| self.cfg.onset_sigma * v));
        for r in 0..4 {
            let v = band.map_or(left[r], |b| left[r].clamp(-b[r], b[r]));
            self.mean_square[r] += k * (v * v - self.mean_square[r]);
        }
        self.learnt_s += dt_s;
    }

    /// RMS of each row in healthy flight, once `noise_time_s` of it has been seen.
    pub fn noise(&self) -> Option<[f64; 4]> {
        (self.cfg.enabled && self.learnt_s >= self.cfg.noise_time_s).then(|| {
            let mut s = [0.0; 4];
            for r in 0..4 {
                s[r] = self.mean_square[r].max(MEAN_SQUARE_FLOOR[r]).sqrt();
            }
            s
        })
    }

    /// The weight the thrust row earns by its noise: the roll and pitch rows' weight times
    /// their noise over its own (squared), so that each row's noise counts alike; never below
    /// the configured `row_weights[0]`. None until the noise is measured.
    pub fn selection_weight(&self, row_weights: &[f64; 4]) -> Option<f64> {
        let s = self.noise()?;
        let moment_w = 0.5 * (row_weights[1] + row_weights[2]);
        let moment_ms = 0.5 * (s[1] * s[1] + s[2] * s[2]);
        let w = moment_w * moment_ms / (s[0] * s[0]);
        w.is_finite().then(|| w.max(row_weights[0]))
    }
}
