use std::time::Instant;

/// Median and 99th percentile of a timed hot path, in microseconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stats {
    pub median: f64,
    pub p99: f64,
    pub samples: usize,
}

impl Stats {
    /// Order statistics of `samples_us`; `None` when there are none.
    pub fn from_samples(samples_us: &mut [f64]) -> Option<Stats> {
        if samples_us.is_empty() {
            return None;
        }
        samples_us.sort_by(|a, b| a.total_cmp(b));
        let at = |q: f64| samples_us[((samples_us.len() - 1) as f64 * q).round() as usize];
        Some(Stats {
            median: at(0.5),
            p99: at(0.99),
            samples: samples_us.len(),
        })
    }

    pub fn to_json(self) -> serde_json::Value {
        serde_json::json!({ "median": self.median, "p99": self.p99, "samples": self.samples })
    }
}

/// Times `iterations` calls of `f` one by one, after `iterations / 10` warm-up calls.
pub fn time_us(iterations: usize, mut f: impl FnMut()) -> Stats {
    for _ in 0..iterations / 10 {
        f();
    }
    let mut samples = Vec::with_capacity(iterations.max(1));
    for _ in 0..iterations.max(1) {
        let t0 = Instant::now();
        f();
        samples.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    Stats::from_samples(&mut samples).expect("at least one sample")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_statistics_pick_the_right_samples() {
        let mut s: Vec<f64> = (1..=101).rev().map(f64::from).collect();
        let st = Stats::from_samples(&mut s).unwrap();
        assert_eq!(st.median, 51.0);
        assert_eq!(st.p99, 100.0);
        assert!(Stats::from_samples(&mut []).is_none());
    }
}
