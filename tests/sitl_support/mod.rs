//! Closed-loop tests against the real ArduCopter SITL binary (docs/sitl.md): finding and
//! starting it, a ground station that flies it and records its truth, the real `nfft run`
//! beside it, and the measures the tests assert.
#![allow(dead_code)]

pub mod bridge;
pub mod channel_log;
pub mod flight;
pub mod gcs;
pub mod metrics;
pub mod report;
pub mod sitl;
