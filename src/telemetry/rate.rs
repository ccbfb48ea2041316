//! Streams that arrive slower than the vehicle granted: measured on the vehicle's clock, so
//! a simulation at a speedup and a real flight read the same.
//!
//! The stale-stream monitor (`streams.rs`) catches silence; this catches a stream that still
//! flows but thinner (a saturated radio, a loaded flight controller, a rate cut by the GCS),
//! which degrades the estimator's bandwidth without stopping it, so the operator is told.

use super::request::StreamGrant;

/// Streams watched at most (the five of `ALL_STREAMS`, with room for more).
const MAX_WATCHED: usize = 8;

/// A stream below `SLOW_FRACTION` of its granted rate over a window is slow.
pub const SLOW_FRACTION: f64 = 0.75;
/// The measuring window, µs of vehicle time.
pub const WINDOW_US: u64 = 1_000_000;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlowStream {
    pub message_id: u32,
    pub message_name: &'static str,
    pub measured_hz: f64,
    pub granted_hz: f64,
}

impl std::fmt::Display for SlowStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} at {:.0} Hz, {:.0} Hz granted",
            self.message_name, self.measured_hz, self.granted_hz
        )
    }
}

#[derive(Debug, Clone)]
pub struct RateMonitor {
    ids: [u32; MAX_WATCHED],
    names: [&'static str; MAX_WATCHED],
    granted_hz: [f64; MAX_WATCHED],
    counts: [u32; MAX_WATCHED],
    measured_hz: [Option<f64>; MAX_WATCHED],
    len: usize,
    window_start_us: Option<u64>,
}

impl Default for RateMonitor {
    fn default() -> Self {
        RateMonitor {
            ids: [0; MAX_WATCHED],
            names: [""; MAX_WATCHED],
            granted_hz: [0.0; MAX_WATCHED],
            counts: [0; MAX_WATCHED],
            measured_hz: [None; MAX_WATCHED],
            len: 0,
            window_start_us: None,
        }
    }
}

impl RateMonitor {
    /// Watches what the vehicle granted (a new grant starts the measurement again).
    pub fn set_grants(&mut self, grants: &[StreamGrant]) {
        *self = RateMonitor::default();
        for g in grants
            .iter()
            .filter(|g| g.interval_us > 0)
            .take(MAX_WATCHED)
        {
            self.ids[self.len] = g.message_id;
            self.names[self.len] = g.message_name;
            self.granted_hz[self.len] = 1e6 / f64::from(g.interval_us);
            self.len += 1;
        }
    }

    /// Counts one message of `message_id` stamped `vehicle_time_us`. When this closes a
    /// window: `Some(changed)`, whether the set of slow streams changed; `None` otherwise.
    pub fn observe(&mut self, message_id: u32, vehicle_time_us: u64) -> Option<bool> {
        let k = self.ids[..self.len]
            .iter()
            .position(|&id| id == message_id)?;
        let start = *self.window_start_us.get_or_insert(vehicle_time_us);
        // A clock that went back (a reboot) or a long gap (the stale monitor's business)
        // starts a fresh window without judging the old one.
        if vehicle_time_us < start || vehicle_time_us - start > 5 * WINDOW_US {
            self.restart(vehicle_time_us);
            self.counts[k] = 1;
            return None;
        }
        if vehicle_time_us - start < WINDOW_US {
            self.counts[k] += 1;
            return None;
        }
        let before = self.slow_mask();
        let elapsed_s = (vehicle_time_us - start) as f64 * 1e-6;
        for i in 0..self.len {
            self.measured_hz[i] = Some(f64::from(self.counts[i]) / elapsed_s);
        }
        self.restart(vehicle_time_us);
        self.counts[k] = 1;
        Some(self.slow_mask() != before)
    }

    fn restart(&mut self, t_us: u64) {
        self.window_start_us = Some(t_us);
        self.counts = [0; MAX_WATCHED];
    }

    fn is_slow(&self, i: usize) -> bool {
        self.measured_hz[i].is_some_and(|m| m < SLOW_FRACTION * self.granted_hz[i])
    }

    fn slow_mask(&self) -> u32 {
        (0..self.len)
            .filter(|&i| self.is_slow(i))
            .fold(0, |m, i| m | (1 << i))
    }

    /// The streams slow over the last full window.
    pub fn slow(&self) -> impl Iterator<Item = SlowStream> + '_ {
        (0..self.len)
            .filter(|&i| self.is_slow(i))
            .map(|i| SlowStream {
                message_id: self.ids[i],
                message_name: self.names[i],
                measured_hz: self.measured_hz[i].unwrap_or(0.0),
                granted_hz: self.granted_hz[i],
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::Stream;

    fn grant(id: u32, interval_us: u32) -> StreamGrant {
        StreamGrant {
            stream: Stream::Imu,
            message_id: id,
            message_name: "HIGHRES_IMU",
            interval_us,
        }
    }

    #[test]
    fn a_stream_at_half_its_granted_rate_is_slow_and_recovers() {
        let mut m = RateMonitor::default();
        m.set_grants(&[grant(105, 5_000), grant(31, 5_000)]);
        let mut changed = Vec::new();
        // 2 s at the granted 200 Hz, then 3 s with message 105 at 100 Hz, then 200 Hz again.
        for k in 0..2_000u64 {
            let t = k * 5_000 / 2;
            let id = if k % 2 == 0 { 105 } else { 31 };
            let thinned = (800..1_400).contains(&k) && id == 105 && k % 4 == 0;
            if !thinned && m.observe(id, t) == Some(true) {
                changed.push((t / 1000, m.slow().collect::<Vec<_>>()));
            }
        }
        assert_eq!(changed.len(), 2, "{changed:?}");
        let (t_slow, slow) = &changed[0];
        assert!(
            *t_slow >= 2_000 && *t_slow <= 3_100,
            "flagged at {t_slow} ms"
        );
        assert_eq!(slow.len(), 1);
        assert!((slow[0].measured_hz - 100.0).abs() < 15.0, "{}", slow[0]);
        assert_eq!(
            slow[0].to_string(),
            format!(
                "HIGHRES_IMU at {:.0} Hz, 200 Hz granted",
                slow[0].measured_hz
            )
        );
        assert!(changed[1].1.is_empty(), "recovered: {changed:?}");
    }

    #[test]
    fn ungranted_messages_and_clock_jumps_are_not_judged() {
        let mut m = RateMonitor::default();
        m.set_grants(&[grant(105, 5_000)]);
        assert_eq!(m.observe(999, 10), None);
        assert_eq!(m.observe(105, 10_000_000), None);
        assert_eq!(m.observe(105, 100), None);
        assert_eq!(m.slow().count(), 0);
    }
}
