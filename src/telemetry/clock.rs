//! The vehicle's clock, seen from the host: every sample is stamped in µs since the flight
//! controller booted, including messages that carry no time of their own (ESC_TELEMETRY) and
//! 32-bit timestamps that wrap (SERVO_OUTPUT_RAW's `time_usec`, every 71.6 min).

use super::decode::MessageTime;

const WRAP_US: u64 = 1 << 32;

/// Tracks the latest vehicle time and its offset from host time.
#[derive(Debug, Clone, Default)]
pub struct VehicleClock {
    /// Vehicle µs − host µs at the latest timed message.
    offset_us: Option<i64>,
    latest_vehicle_us: u64,
}

impl VehicleClock {
    pub fn new() -> Self {
        Self::default()
    }

    /// The latest vehicle time seen, µs since boot.
    pub fn latest_us(&self) -> Option<u64> {
        self.offset_us.map(|_| self.latest_vehicle_us)
    }

    /// Converts a message's own time to µs since boot, or estimates it from host time for a
    /// message without one. `None` until a timed message has been seen.
    pub fn stamp(&mut self, host_time_us: u64, time: MessageTime) -> Option<u64> {
        let vehicle_us = match time {
            MessageTime::BootUs(t) => t,
            MessageTime::BootMs(t) => u64::from(t) * 1000,
            MessageTime::BootUs32(t) => {
                let Some(reference) = self.latest_us() else {
                    // No reference yet: take it as is, right for the first 71 minutes.
                    return self.observe(host_time_us, u64::from(t));
                };
                // The unwrapped value closest to the latest vehicle time.
                let base = reference & !(WRAP_US - 1);
                [base.wrapping_sub(WRAP_US), base, base + WRAP_US]
                    .into_iter()
                    .map(|b| b.wrapping_add(u64::from(t)))
                    .min_by_key(|c| c.abs_diff(reference))
                    .unwrap_or(u64::from(t))
            }
            MessageTime::None => {
                let offset = self.offset_us?;
                return Some(host_time_us.saturating_add_signed(offset));
            }
        };
        self.observe(host_time_us, vehicle_us)
    }

    fn observe(&mut self, host_time_us: u64, vehicle_us: u64) -> Option<u64> {
        // A vehicle that rebooted restarts its clock: follow it rather than hold on to the old one.
        self.latest_vehicle_us = vehicle_us;
        self.offset_us = Some(vehicle_us as i64 - host_time_us as i64);
        Some(vehicle_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn untimed_messages_follow_the_vehicle_and_u32_unwraps() {
        let mut c = VehicleClock::new();
        assert_eq!(c.stamp(1_000, MessageTime::None), None);
        assert_eq!(c.stamp(1_000, MessageTime::BootMs(5)), Some(5_000));
        assert_eq!(c.stamp(1_500, MessageTime::None), Some(5_500));
        let near_wrap = WRAP_US - 10;
        assert_eq!(
            c.stamp(2_000, MessageTime::BootUs(near_wrap)),
            Some(near_wrap)
        );
        assert_eq!(
            c.stamp(2_030, MessageTime::BootUs32(20)),
            Some(WRAP_US + 20)
        );
        assert_eq!(
            c.stamp(2_040, MessageTime::BootUs32(u32::MAX - 5)),
            Some(WRAP_US - 6)
        );
    }
}
