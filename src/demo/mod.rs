//! `nfft demo`: the paper's experiment on the embedded vehicle, with and without the bridge.

pub mod fall;
pub mod figures;
pub mod in_process;
pub mod metrics;
pub mod scenario;
pub mod verdict;
