//! `nfft bench`: times every hot path. Speed targets live here, not in timed tests.
//!
//! Each part of the pipeline adds one module here with a `run(&mut Report)` that inserts its
//! own keys, so the JSON keys stay the ones the issues name.

pub mod allocate;
pub mod channel;
pub mod estimate;
pub mod estimate_ambiguous;
pub mod pipeline;
pub mod sim;
pub mod stats;

pub use stats::{time_us, Stats};

use serde_json::{Map, Value};

/// What `nfft bench --json` prints: one object, one key per measured quantity.
#[derive(Default)]
pub struct Report {
    pub values: Map<String, Value>,
}

impl Report {
    pub fn insert_stats(&mut self, key: &str, stats: Stats) {
        self.values.insert(key.to_string(), stats.to_json());
    }

    pub fn insert_number(&mut self, key: &str, value: f64) {
        self.values
            .insert(key.to_string(), serde_json::json!(value));
    }
}

/// Runs every benchmark in turn, single-threaded, and returns the report.
pub fn run_all() -> Report {
    #[allow(unused_mut)]
    let mut report = Report::default();
    allocate::run(&mut report);
    channel::run(&mut report);
    estimate::run(&mut report);
    estimate_ambiguous::run(&mut report);
    pipeline::run(&mut report);
    sim::run(&mut report);
    report
}
