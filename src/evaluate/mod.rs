//! `nfft evaluate`: the paper's Table I and Figs. 5–7 in simulation, and a Monte-Carlo
//! campaign over motors, speeds, wind and failure kinds (issue #8, docs/evaluate.md).
//!
//! Every flight runs in-process and in simulated time through the bridge's own
//! `run::Pipeline`: `flight::fly` is a pure function of its spec, so the tests assert it.

pub mod controller;
pub mod detection;
pub mod evaluation;
pub mod excursion;
pub mod feed;
pub mod flight;
pub mod metrics;
pub mod mixer_script;
pub mod monte_carlo;
pub mod paper;
pub mod plots;
pub mod report;

pub use controller::Controller;
pub use evaluation::{evaluate, Acceptance, Evaluation, EvaluationPlan};
pub use flight::{fly, EvalSetup, FlightRecord, FlightSpec, Route};

#[derive(Debug, thiserror::Error)]
pub enum EvaluateError {
    #[error(transparent)]
    Vehicle(#[from] crate::model::ModelError),
    #[error(transparent)]
    EstimatorConfig(#[from] crate::estimate::config::ConfigError),
    #[error("bridge pipeline: {0}")]
    Pipeline(#[from] crate::run::PipelineError),
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    #[error("{path}: cannot write: {source}")]
    Write {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
}
