//! The vehicle: geometry, rotors, ArduCopter's output chain and the nominal actuation matrix B0.

pub mod factors;

pub use factors::{FactorTable, MotorFactors, MAX_MOTORS};
