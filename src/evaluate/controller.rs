//! The five controllers the evaluation compares (issue #8; paper §IV-B, Table I).

use crate::estimate::config::EstimatorConfig;
use crate::run::pipeline::AllocationMethod;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Controller {
    /// No bridge: ArduCopter's nominal mixer and its own PID behaviour.
    Baseline,
    /// Eq. 25: the learned residual force as position feed-forward, nominal mixer.
    NeuralFly,
    /// The full pipeline: identification, eq. 32–33 allocation, feed-forward.
    Nfft,
    /// The true η from the simulator drives the same allocation; same feed-forward.
    Omniscient,
    /// The same identification; the failed motor's column zeroed and re-inverted (PX4).
    Px4Style,
}

/// γ of eq. 23 for the Neural-Fly-only controller: the paper notes that as γ → ∞ no
/// effectiveness adaptation occurs, which leaves φâ alone to explain the residual (eq. 25).
pub const NEURAL_FLY_ONLY_L1_WEIGHT: f64 = 1e6;

impl Controller {
    pub const ALL: [Controller; 5] = [
        Controller::Baseline,
        Controller::NeuralFly,
        Controller::Nfft,
        Controller::Omniscient,
        Controller::Px4Style,
    ];

    /// The `--json` key.
    pub fn key(self) -> &'static str {
        match self {
            Controller::Baseline => "baseline",
            Controller::NeuralFly => "neural_fly",
            Controller::Nfft => "nfft",
            Controller::Omniscient => "omniscient",
            Controller::Px4Style => "px4_style",
        }
    }

    /// The paper's name.
    pub fn label(self) -> &'static str {
        match self {
            Controller::Baseline => "Baseline",
            Controller::NeuralFly => "Neural-Fly",
            Controller::Nfft => "NFFT",
            Controller::Omniscient => "Omniscient",
            Controller::Px4Style => "PX4-style",
        }
    }

    /// Whether the bridge's pipeline runs at all.
    pub fn runs_pipeline(self) -> bool {
        self != Controller::Baseline
    }

    /// Whether its mixer tables reach the vehicle.
    pub fn applies_mixer(self) -> bool {
        matches!(
            self,
            Controller::Nfft | Controller::Omniscient | Controller::Px4Style
        )
    }

    pub fn allocation(self) -> AllocationMethod {
        match self {
            Controller::Px4Style => AllocationMethod::Px4Reinvert,
            _ => AllocationMethod::MaxAuthority,
        }
    }

    /// The estimator this controller runs, from the bridge's own tuning.
    pub fn estimator_config(self, base: &EstimatorConfig) -> EstimatorConfig {
        let mut cfg = base.clone();
        if self == Controller::NeuralFly {
            cfg.effectiveness.l1_weight = NEURAL_FLY_ONLY_L1_WEIGHT;
        }
        cfg
    }
}
