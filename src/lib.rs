//! nfft: Neural-Fly for Fault Tolerance, a companion-computer bridge for ArduCopter.
//!
//! Data flows one way: link → telemetry → estimate → allocate → channel → link.
//! `model` is below all of them; `sim` is the embedded vehicle that stands in for a real one.

pub mod bench;
pub mod estimate;
pub mod model;
