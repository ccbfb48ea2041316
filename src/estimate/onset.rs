//! The onset hold: from the first unexplained moment of a failure until its identification
//! has settled, nothing that adapts in healthy flight may learn.
//!
//! A failure's thrust deficit reaches the force residual at once, but the ℓ1 estimate names a
//! motor only after ~0.1 s. Meanwhile φâ, adapting on the force residual, learnt the deficit
//! as lift (SITL hover-m4m7-half: 0.55 N in 0.25 s, 0.9 N by 1 s), and the thrust row, the
//! only evidence that separates some double failures, was spent. Thrust, roll or pitch that
//! the model leaves unexplained beyond their noise band is the earliest sign: on SITL the body
//! rates leave theirs 10–35 ms after a motor dies.

use nalgebra::Vector3;

use super::config::ThrustRowConfig;

/// Whether to hold, from one update to the next.
pub struct OnsetHold {
    cfg: ThrustRowConfig,
    /// How long the current stretch of doubt has lasted, s.
    doubt_s: f64,
    /// The motors below ζ at the last update, and how long they have stood unchanged, s.
    suspects: u16,
    unchanged_s: f64,
    holding: bool,
}

/// What the estimator knows at one update.
#[derive(Clone, Copy, Debug)]
pub struct OnsetInput {
    pub dt_s: f64,
    /// Roll, pitch and yaw moments the fault model leaves unexplained, N·m.
    pub unexplained_nm: Vector3<f64>,
    /// The thrust the whole model (fault model, calibration and φâ) leaves unexplained, N.
    pub thrust_left_n: f64,
    /// The rows' healthy-flight RMS [thrust, roll, pitch, yaw], once measured.
    pub noise: Option<[f64; 4]>,
    /// Motors whose raw η̂ is below ζ (bit i = motor i+1).
    pub suspects: u16,
    /// Some motor's raw η̂ is below `debias_candidate` (in doubt, if not yet suspected).
    pub doubt: bool,
    pub ambiguous: bool,
    /// The search doubts the named motors and is timing it (effectiveness.rs `doubted`): the
    /// identification is not settled, whatever the suspects do meanwhile.
    pub doubting: bool,
}

impl OnsetHold {
    pub fn new(cfg: ThrustRowConfig) -> Self {
        OnsetHold {
            cfg,
            doubt_s: 0.0,
            suspects: 0,
            unchanged_s: 0.0,
            holding: false,
        }
    }

    pub fn reset(&mut self) {
        self.doubt_s = 0.0;
        self.suspects = 0;
        self.unchanged_s = 0.0;
        self.holding = false;
    }

    pub fn holding(&self) -> bool {
        self.holding
    }

    /// True while φâ and the thrust row's calibration must hold.
    pub fn update(&mut self, x: &OnsetInput) -> bool {
        if !self.cfg.enabled {
            self.holding = x.ambiguous;
            return self.holding;
        }
        let dt = if x.dt_s.is_finite() {
            x.dt_s.max(0.0)
        } else {
            0.0
        };
        // Not yaw: the yaw row is too clean on SITL (σ ~ 1e-4 N·m) to set a band by, and every
        // rotor is off the centre, so every failure moves roll or pitch.
        // The thrust row too: a failure takes thrust at once, and it is the row whose
        // evidence the hold exists to keep.
        let beyond = x.noise.is_some_and(|s| {
            let rows = [x.thrust_left_n, x.unexplained_nm[0], x.unexplained_nm[1]];
            (0..3).any(|k| !rows[k].is_finite() || rows[k].abs() > self.cfg.onset_sigma * s[k])
        });
        if x.suspects == self.suspects {
            self.unchanged_s += dt;
        } else {
            self.suspects = x.suspects;
            self.unchanged_s = 0.0;
        }
        let doubt = beyond || x.doubt || x.ambiguous || x.suspects != 0;
        self.doubt_s = if doubt { self.doubt_s + dt } else { 0.0 };
        let deciding = x.ambiguous || x.doubting;
        let settled = x.suspects != 0 && !deciding && self.unchanged_s >= self.cfg.settle_s;
        // A manoeuvre moves the moments too; with no motor suspected the hold lapses.
        let lapsed = x.suspects == 0 && !deciding && self.doubt_s > self.cfg.onset_max_s;
        self.holding = x.ambiguous || (doubt && !settled && !lapsed);
        self.holding
    }
}
