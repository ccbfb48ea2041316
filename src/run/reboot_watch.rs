//! Tells a vehicle that rebooted (its clock starts again from 0) from a stray old sample (a
//! frame replayed from the vehicle's own address, or a corrupted one whose CRC matched): a
//! reboot moves every sample back, a stray one moves one. A single sample must not end the
//! session, because a new session starts from the nominal mixer: one replayed frame would
//! otherwise take a failure mixer away from a vehicle flying on it. Plain synchronous code.

/// A stamp this far behind the latest one is not stream interleaving (a few ms), µs.
pub const STEP_BACK_US: u64 = 1_000_000;
/// Consecutive timed samples behind the latest that make a reboot. At the bridge's stream
/// rates (hundreds per second) a rebooted vehicle gives them in well under a second; a
/// stray old frame among live ones never does.
pub const CONFIRM_SAMPLES: u32 = 25;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stamp {
    /// In step with the vehicle's clock: use it.
    Fresh,
    /// Far behind the latest, not (yet) a reboot: drop it, and count it.
    Stale,
    /// The vehicle's clock went back from `from_us` and stayed back: it rebooted.
    Rebooted { from_us: u64, to_us: u64 },
}

#[derive(Debug, Default)]
pub struct RebootWatch {
    latest_us: Option<u64>,
    behind: u32,
}

impl RebootWatch {
    pub fn observe(&mut self, time_boot_us: u64) -> Stamp {
        match self.latest_us {
            Some(latest) if time_boot_us + STEP_BACK_US < latest => {
                self.behind += 1;
                if self.behind >= CONFIRM_SAMPLES {
                    Stamp::Rebooted {
                        from_us: latest,
                        to_us: time_boot_us,
                    }
                } else {
                    Stamp::Stale
                }
            }
            _ => {
                self.behind = 0;
                self.latest_us = Some(self.latest_us.map_or(time_boot_us, |l| l.max(time_boot_us)));
                Stamp::Fresh
            }
        }
    }

    /// The latest vehicle time seen, µs.
    pub fn latest_us(&self) -> Option<u64> {
        self.latest_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stray_old_sample_is_stale_and_a_clock_that_stays_back_is_a_reboot() {
        let mut w = RebootWatch::default();
        for t in (10_000_000..12_000_000).step_by(5_000) {
            assert_eq!(w.observe(t), Stamp::Fresh);
        }
        // Replayed frames from 10 s, one at a time among live ones: never a reboot.
        for k in 0..100 {
            assert_eq!(w.observe(10_000_000), Stamp::Stale);
            assert_eq!(w.observe(12_000_000 + k * 5_000), Stamp::Fresh);
        }
        // Interleaving by a few ms is not even stale.
        assert_eq!(w.observe(12_000_000), Stamp::Fresh);
        // The vehicle rebooted: every sample from 0.
        let mut end = None;
        for n in 0..CONFIRM_SAMPLES as u64 {
            match w.observe(n * 5_000) {
                Stamp::Stale => {}
                Stamp::Rebooted { from_us, to_us } => end = Some((n, from_us, to_us)),
                Stamp::Fresh => panic!("a sample 12 s back taken as fresh"),
            }
        }
        let (n, from_us, to_us) = end.expect("no reboot");
        assert_eq!(n, CONFIRM_SAMPLES as u64 - 1);
        assert_eq!(from_us, 12_495_000);
        assert_eq!(to_us, n * 5_000);
    }
}
