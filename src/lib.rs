//! nfft: Neural-Fly for Fault Tolerance, a companion-computer bridge for ArduCopter.
//!
//! Data flows one way: link → telemetry → estimate → allocate → channel → link.
//! `model` is below all of them; `sim` is the embedded vehicle that stands in for a real one.

// `!(x <= limit)` is how this crate rejects NaN along with out-of-range values: every bound
// check on data headed for a flight controller must fail closed, and the `partial_cmp` spelling
// clippy suggests hides that.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Linear algebra over motor and axis indices reads best as the index loops of the equations.
#![allow(clippy::needless_range_loop)]

pub mod allocate;
pub mod bench;
pub mod channel;
pub mod cli;
pub mod demo;
pub mod estimate;
pub mod evaluate;
pub mod learn;
pub mod link;
pub mod model;
pub mod plot;
pub mod run;
pub mod scripting;
pub mod sim;
pub mod sitl;
pub mod telemetry;
