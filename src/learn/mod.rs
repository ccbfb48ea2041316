//! `nfft train`: offline DAIML training of Neural-Fly's basis φ (docs/learn.md).
//!
//! Data flows one way: recorded telemetry (.tlog or CSV, `telemetry_csv`) → the bridge's own
//! pipeline, whose residual meter gives the labels and whose identification marks failures
//! (`dataset`) → DAIML (`daiml`, behind the `train` cargo feature) → an `nfft-phi-v1` weights
//! file (`weights`) that the estimator loads. `evaluate` scores any basis the estimator can
//! run (the trained φ loaded back through the estimator's own loader, or the analytic drag
//! basis) by the least-squares fit of a per condition; `record` flies the embedded vehicle
//! on random trajectories to make training data without hardware.

pub mod dataset;
pub mod evaluate;
pub mod features;
pub mod record;
pub mod telemetry_csv;
pub mod weights;

#[cfg(feature = "train")]
pub mod daiml;
#[cfg(feature = "train")]
pub mod loss_curves;
#[cfg(feature = "train")]
pub mod train_run;
