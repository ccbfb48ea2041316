//! The vehicle: geometry, rotors, ArduCopter's output chain and the nominal actuation matrix B0.
//!
//! `Vehicle::load` reads a TOML file from `params/`; everything else in the program (estimator,
//! allocator, simulator, flight-controller model) takes its numbers from the resulting `Vehicle`.
//! docs/model.md documents the file format and the equations.

pub mod error;
pub mod factors;
pub mod normalise;
pub mod output_chain;
pub mod script_frame;
pub mod toml_spans;
pub mod vehicle;

pub use error::ModelError;
pub use factors::{FactorTable, MotorFactors, MAX_MOTORS};
pub use normalise::normalise_rpy_factors;
pub use output_chain::OutputChain;
pub use vehicle::{Aero, EscRpm, FcTune, Rotor, RpmLaw, Spin, Vehicle, YawTorqueModel};
