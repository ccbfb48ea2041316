//! The NFFT estimator (paper §III-A and §III-B): residual measurement, ℓ1-sparse motor
//! effectiveness, Neural-Fly residual-force adaptation, and their combination (eq. 5).
//!
//! Everything here is synchronous math with no I/O and no allocation per update; `Estimator`
//! is the one struct the rest of the program drives (`update(&Sample) -> Estimate`).
//! docs/estimator.md gives the equations as implemented.

// The math here is small dense linear algebra on fixed arrays; index loops read like the
// equations they implement, iterator chains over several arrays at once would not.
#![allow(clippy::needless_range_loop)]

pub mod basis;
pub mod box_qp;
pub mod config;
pub mod continuous;
pub mod detect;
pub mod effectiveness;
pub mod excitation;
pub mod identifiability;
pub mod neural_fly;
pub mod nfft;
pub mod onset;
pub mod residual;
pub mod rotor_drag;
pub mod rpm;
pub mod safetensors;
pub mod sample;
pub mod split_sums;
pub mod subset;
pub mod thrust_curve;
pub mod thrust_row;

pub use config::{EstimatorConfig, ExcitationConfig};
pub use excitation::Excitation;
pub use nfft::{Estimate, Estimator, EstimatorError, Status};
pub use residual::{Skip, VehicleParams};
pub use sample::{
    AttitudeSample, ImuSample, MotorOutputs, MotorSample, RpmSample, Sample, VelocitySample,
};
pub use thrust_curve::{MotThrustCurve, PwmToThrust};
