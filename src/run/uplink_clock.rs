//! The clock the uplink paces by: the vehicle's own (time_boot_ms of the latest estimate),
//! run on by the wall clock between estimates.
//!
//! The script's watchdog (NFFT_TIMEOUT) and the heartbeats that feed it are in vehicle time.
//! Paced by the wall clock alone, a SITL run at `--speedup N` would see the bridge's 100 ms
//! heartbeat every 100·N ms of vehicle time, and trip the watchdog above N ≈ 4. The wall clock
//! still carries the clock on when telemetry stops, so heartbeats, ack time-outs and the
//! link-down test keep running without samples. On a real vehicle both clocks run at one rate.

use std::time::Instant;

#[derive(Debug, Clone)]
pub struct UplinkClock {
    /// Reading = vehicle time + offset, run on by the wall clock since that vehicle time was
    /// seen. The offset changes only when the vehicle's clock starts (first sample) or goes
    /// back (a reboot), so the clock never steps back.
    offset_ms: i64,
    vehicle_ms: Option<u64>,
    seen_at: Instant,
    last_ms: u64,
}

impl UplinkClock {
    pub fn new(now: Instant) -> Self {
        Self {
            offset_ms: 0,
            vehicle_ms: None,
            seen_at: now,
            last_ms: 0,
        }
    }

    /// The reading at `now`, given the latest vehicle time known (`None` before any).
    pub fn now_ms(&mut self, vehicle_ms: Option<u64>, now: Instant) -> u64 {
        // After a gap the wall clock may have run ahead of the vehicle's: the reading then
        // holds until the vehicle catches up, rather than count the gap twice.
        self.last_ms = self.last_ms.max(self.reading(now));
        if let Some(v) = vehicle_ms.filter(|v| Some(*v) != self.vehicle_ms) {
            if self.vehicle_ms.is_none_or(|prev| v < prev) {
                self.offset_ms = self.last_ms as i64 - v as i64;
            }
            self.vehicle_ms = Some(v);
            self.seen_at = now;
            self.last_ms = self.last_ms.max(self.reading(now));
        }
        self.last_ms
    }

    fn reading(&self, now: Instant) -> u64 {
        let base = self
            .vehicle_ms
            .map_or(0, |v| (v as i64 + self.offset_ms).max(0) as u64);
        base + now.saturating_duration_since(self.seen_at).as_millis() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn at(t0: Instant, ms: u64) -> Instant {
        t0 + Duration::from_millis(ms)
    }

    #[test]
    fn follows_a_sped_up_vehicle_and_runs_on_without_it() {
        let t0 = Instant::now();
        let mut c = UplinkClock::new(t0);
        assert_eq!(c.now_ms(None, at(t0, 5)), 5);
        // The first sample anchors the clock where it is.
        assert_eq!(c.now_ms(Some(1000), at(t0, 10)), 10);
        // A vehicle at 4x: 40 ms of vehicle time per 10 ms of wall time.
        for k in 1..=9u64 {
            assert_eq!(
                c.now_ms(Some(1000 + 40 * k), at(t0, 10 + 10 * k)),
                10 + 40 * k
            );
        }
        // Telemetry stops at vehicle 1360 (reading 370): the wall clock carries it on.
        assert_eq!(c.now_ms(Some(1360), at(t0, 350)), 370 + 250);
        // Samples resume behind that: held, not stepped back and not counted twice...
        assert_eq!(c.now_ms(Some(1370), at(t0, 351)), 621);
        // ...until the vehicle is past it.
        assert_eq!(c.now_ms(Some(1700), at(t0, 352)), 710);
    }

    #[test]
    fn a_vehicle_reboot_does_not_turn_it_back() {
        let t0 = Instant::now();
        let mut c = UplinkClock::new(t0);
        assert_eq!(c.now_ms(Some(50_000), t0), 0);
        assert_eq!(c.now_ms(Some(50_020), at(t0, 20)), 20);
        assert_eq!(c.now_ms(Some(300), at(t0, 25)), 25);
        assert_eq!(c.now_ms(Some(320), at(t0, 30)), 45);
    }
}
