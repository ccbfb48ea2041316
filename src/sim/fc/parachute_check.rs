//! ArduCopter's automatic parachute release (ArduCopter/crash_check.cpp `parachute_check`, run
//! every main loop): with CHUTE_ENABLED, armed and flying, the release fires after the attitude
//! controller's thrust-vector error has stayed over 30° for a second's worth of loops while the
//! barometric altitude keeps falling below where the loss began. A loop under 30° takes one
//! count back; a loop at or above the starting altitude resets the count; the first count must
//! come above CHUTE_ALT_MIN. This is the baseline a quad's motor loss meets without nfft.

const ANGLE_DEVIATION_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;
const TRIGGER_S: f64 = 1.0;

#[derive(Clone, Copy, Debug, Default)]
pub struct ParachuteCheck {
    count: u32,
    /// Barometric altitude when the loss began, cm: ArduCopter compares whole centimetres.
    alt_start_cm: i32,
}

/// What the check reads each loop.
#[derive(Clone, Copy, Debug)]
pub struct ParachuteCheckInput {
    pub enabled: bool,
    pub armed: bool,
    /// ACRO and FLIP tumble on purpose.
    pub acro_or_flip: bool,
    pub landed: bool,
    /// Altitude above home, m.
    pub altitude_m: f64,
    /// CHUTE_ALT_MIN, m; 0 disables the floor.
    pub alt_min_m: f64,
    pub att_error_rad: f64,
}

impl ParachuteCheck {
    /// One loop at `loop_rate_hz`; true when the parachute is to be released now.
    pub fn update(&mut self, i: &ParachuteCheckInput, loop_rate_hz: f64) -> bool {
        if !i.enabled {
            return false;
        }
        if !i.armed || i.acro_or_flip || i.landed {
            self.count = 0;
            return false;
        }
        if self.count == 0 && i.alt_min_m != 0.0 && i.altitude_m < i.alt_min_m {
            return false;
        }
        if i.att_error_rad.is_nan() || i.att_error_rad <= ANGLE_DEVIATION_RAD {
            self.count = self.count.saturating_sub(1);
            return false;
        }
        let trigger = (TRIGGER_S * loop_rate_hz).round() as u32;
        if self.count < trigger {
            self.count += 1;
        }
        let alt_cm = (i.altitude_m * 100.0).round() as i32;
        if self.count == 1 {
            self.alt_start_cm = alt_cm;
        } else if alt_cm >= self.alt_start_cm {
            self.count = 0;
        } else if self.count >= trigger {
            self.count = 0;
            return true;
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RATE: f64 = 400.0;

    fn tumbling(altitude_m: f64) -> ParachuteCheckInput {
        ParachuteCheckInput {
            enabled: true,
            armed: true,
            acro_or_flip: false,
            landed: false,
            altitude_m,
            alt_min_m: 10.0,
            att_error_rad: 45f64.to_radians(),
        }
    }

    /// Loops until the release, falling `sink_m` per loop; the loop count, if it fired.
    fn loops_to_release(
        check: &mut ParachuteCheck,
        start_m: f64,
        sink_m: f64,
        f: impl Fn(u32, ParachuteCheckInput) -> ParachuteCheckInput,
    ) -> Option<u32> {
        (0..2000).find(|&n| {
            let i = f(n, tumbling(start_m - sink_m * f64::from(n)));
            check.update(&i, RATE)
        })
    }

    #[test]
    fn a_falling_tumble_releases_after_one_second_of_loops() {
        let mut c = ParachuteCheck::default();
        assert_eq!(loops_to_release(&mut c, 30.0, 0.01, |_, i| i), Some(399));
    }

    #[test]
    fn a_tumble_that_does_not_fall_never_releases() {
        let mut c = ParachuteCheck::default();
        assert_eq!(loops_to_release(&mut c, 30.0, 0.0, |_, i| i), None);
    }

    #[test]
    fn loops_under_30_degrees_take_counts_back() {
        let mut c = ParachuteCheck::default();
        // Every fourth loop upright: three counts up, one down, so two per four loops.
        let n = loops_to_release(&mut c, 30.0, 0.01, |n, mut i| {
            if n % 4 == 3 {
                i.att_error_rad = 0.1;
            }
            i
        })
        .unwrap();
        assert!((790..=800).contains(&n), "{n}");
    }

    #[test]
    fn nothing_starts_below_chute_alt_min_or_when_disabled() {
        let mut c = ParachuteCheck::default();
        assert_eq!(loops_to_release(&mut c, 9.9, 0.001, |_, i| i), None);
        let mut c = ParachuteCheck::default();
        let off = |_, mut i: ParachuteCheckInput| {
            i.enabled = false;
            i
        };
        assert_eq!(loops_to_release(&mut c, 30.0, 0.01, off), None);
    }

    #[test]
    fn a_nan_attitude_error_counts_as_no_loss() {
        let mut c = ParachuteCheck::default();
        let nan = |_, mut i: ParachuteCheckInput| {
            i.att_error_rad = f64::NAN;
            i
        };
        assert_eq!(loops_to_release(&mut c, 30.0, 0.01, nan), None);
    }
}
