//! `nfft demo`: the paper's experiment on the embedded vehicle, with and without the bridge.

pub mod metrics;
pub mod scenario;
