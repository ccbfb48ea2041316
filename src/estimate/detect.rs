//! The detection stage (issue #20): a sequential test that says, within a few telemetry
//! periods, that something the model does not explain has started, before the ℓ1
//! identification can say which motor it is.
//!
//! On each of the rows the onset hold watches (thrust, roll, pitch: estimate/onset.rs), the
//! prediction error of the whole model as the last update left it, in units of that row's
//! healthy-flight σ (thrust_row.rs), feeds a two-sided CUSUM:
//! S± ← max(0, S± + (±z − ν)·Δt). It alarms while some S exceeds h.
//!
//! Integrating over time rather than samples keeps h (σ·s) the same at every telemetry rate.
//! ν is the size of excursion healthy flight makes routinely; h is how long and how far past
//! it an excursion must go. The onset hold's own test is the limit h → 0 with
//! ν = `onset_sigma`.
//!
//! Its alarm acts twice, and never on the mixer directly: the ℓ1 sums restart on the samples
//! since its statistics left zero (estimate/effectiveness.rs `Window`), and a deep crossing of
//! ζ soon after it is confirmed in `DEFAULT_FAST_CONFIRM_MS`, or at speed
//! `DEFAULT_FAST_CONFIRM_AT_SPEED_MS` (run/events.rs). docs/estimator.md
//! §9 measures its delay, its false alarms (evaluate/detection.rs) and what the two buy.

use super::config::DetectionConfig;

/// The rows it watches: [thrust, roll, pitch].
pub const ROWS: usize = 3;

/// One update's prediction error in σ of each row: NaN where the noise is not yet measured.
pub type Innovation = [f64; ROWS];

/// Each sum is held at or below this many thresholds. A failure's or a recovery's innovation of
/// hundreds of σ left a sum at ~90 σ·s, which at ν's 8 σ/s takes 20 s to decay: on SITL, motor 3
/// failed 10 s after motor 1 came back, inside that one alarm, so no alarm rose at its onset
/// and the ℓ1 sums did not restart (named at 0.140 s instead of ~0.050 s). At 2 thresholds an
/// alarm ends h/ν (62 ms at the shipped setting) after its innovation is back within ν.
pub const CAP_THRESHOLDS: f64 = 2.0;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Detection {
    /// The largest CUSUM over the rows and signs, in units of the threshold: ≥ 1 is an alarm.
    pub statistic: f64,
    pub alarm: bool,
}

#[derive(Clone, Debug)]
pub struct Cusum {
    drift_sigma: f64,
    threshold_sigma_s: f64,
    /// Per row, [rising, falling] sums, σ·s.
    sums: [[f64; 2]; ROWS],
}

impl Cusum {
    pub fn new(cfg: &DetectionConfig) -> Self {
        Self::with(cfg.drift_sigma, cfg.threshold_sigma_s)
    }

    /// A test at other settings than the configured ones: the delay and false-alarm curve
    /// (evaluate/detection.rs) runs many over the same innovations.
    pub fn with(drift_sigma: f64, threshold_sigma_s: f64) -> Self {
        Cusum {
            drift_sigma,
            threshold_sigma_s,
            sums: [[0.0; 2]; ROWS],
        }
    }

    pub fn reset(&mut self) {
        self.sums = [[0.0; 2]; ROWS];
    }

    /// Every sum is at zero: nothing unexplained is under way.
    pub fn quiet(&self) -> bool {
        self.sums.iter().flatten().all(|&s| s == 0.0)
    }

    /// One update. A row whose innovation is not finite (noise not yet measured, a bad
    /// sample) is left as it stood: it neither raises nor clears an alarm.
    pub fn update(&mut self, dt_s: f64, z: &Innovation) -> Detection {
        let dt = if dt_s.is_finite() { dt_s.max(0.0) } else { 0.0 };
        let cap = CAP_THRESHOLDS * self.threshold_sigma_s;
        for (s, &v) in self.sums.iter_mut().zip(z) {
            if !v.is_finite() {
                continue;
            }
            s[0] = (s[0] + (v - self.drift_sigma) * dt).clamp(0.0, cap);
            s[1] = (s[1] + (-v - self.drift_sigma) * dt).clamp(0.0, cap);
        }
        let top = self.sums.iter().flatten().fold(0.0_f64, |a, &b| a.max(b));
        let statistic = top / self.threshold_sigma_s;
        Detection {
            statistic,
            alarm: statistic >= 1.0,
        }
    }
}

/// The innovation of one update: `rows` (thrust N, roll and pitch N·m) over `noise`
/// ([thrust, roll, pitch, yaw] RMS, as thrust_row.rs measures it).
pub fn innovation(rows: [f64; ROWS], noise: Option<[f64; 4]>) -> Innovation {
    match noise {
        Some(s) => std::array::from_fn(|k| rows[k] / s[k]),
        None => [f64::NAN; ROWS],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The start of each alarm a run of updates `(time_us, dt_s, innovation)` raises.
    fn alarm_starts(
        drift_sigma: f64,
        threshold_sigma_s: f64,
        updates: impl IntoIterator<Item = (u64, f64, Innovation)>,
    ) -> Vec<u64> {
        let mut cusum = Cusum::with(drift_sigma, threshold_sigma_s);
        let mut was = false;
        let mut starts = Vec::new();
        for (t, dt, z) in updates {
            let alarm = cusum.update(dt, &z).alarm;
            if alarm && !was {
                starts.push(t);
            }
            was = alarm;
        }
        starts
    }

    fn run(c: &mut Cusum, dt: f64, z: Innovation, n: usize) -> Detection {
        (0..n).fold(Detection::default(), |_, _| c.update(dt, &z))
    }

    #[test]
    fn noise_inside_the_drift_never_accumulates() {
        let mut c = Cusum::with(3.0, 0.05);
        for k in 0..100_000 {
            let v = 2.9 * ((k as f64) * 0.37).sin();
            assert!(!c.update(0.0025, &[v, -v, v]).alarm);
        }
    }

    #[test]
    fn a_step_alarms_after_threshold_over_excess_on_either_sign() {
        // 13 σ against a drift of 3: 10 σ of excess, so 0.05 σ·s takes 5 ms.
        for sign in [1.0, -1.0] {
            let mut c = Cusum::with(3.0, 0.05);
            let d = run(&mut c, 0.001, [0.0, 13.0 * sign, 0.0], 4);
            assert!(!d.alarm && (d.statistic - 0.8).abs() < 1e-9, "{d:?}");
            assert!(run(&mut c, 0.001, [0.0, 13.0 * sign, 0.0], 1).alarm);
        }
    }

    #[test]
    fn the_same_excursion_alarms_alike_at_any_rate() {
        let step = |hz: f64| {
            let dt = 1.0 / hz;
            let z: Vec<_> = (0..(hz as usize))
                .map(|k| (k as u64, dt, [8.0, 0.0, 0.0]))
                .collect();
            alarm_starts(3.0, 0.05, z)[0] as f64 * dt
        };
        assert!((step(100.0) - step(400.0)).abs() <= 0.01);
    }

    #[test]
    fn an_unmeasured_or_bad_row_neither_raises_nor_clears() {
        let mut c = Cusum::with(3.0, 0.05);
        run(&mut c, 0.001, [0.0, 13.0, 0.0], 10);
        let d = c.update(0.001, &[f64::NAN, f64::INFINITY, f64::NAN]);
        assert!(d.alarm);
        assert!(
            !Cusum::with(3.0, 0.05)
                .update(1.0, &innovation([9.0; 3], None))
                .alarm
        );
    }

    #[test]
    fn a_huge_excursion_ends_its_alarm_soon_after_it_ends_so_the_next_one_can_rise() {
        // A recovery's 600 σ for 0.3 s, then quiet, then a failure 10 s later (SITL).
        let (nu, h) = (8.0, 0.5);
        let mut z = Vec::new();
        for k in 0..8000u64 {
            let t = k as f64 * 0.0025;
            let v = if t < 0.3 {
                600.0
            } else if t >= 10.0 {
                40.0
            } else {
                0.0
            };
            z.push((k, 0.0025, [0.0, v, 0.0]));
        }
        let starts = alarm_starts(nu, h, z.clone());
        assert_eq!(starts.len(), 2, "{starts:?}");
        let rise_s = starts[1] as f64 * 0.0025 - 10.0;
        // 0.5 σ·s at 32 σ of excess: 15.6 ms.
        assert!((0.015..=0.021).contains(&rise_s), "{rise_s}");
        // and the first alarm is over within h/ν of the excursion's end
        let mut c = Cusum::with(nu, h);
        let end = z
            .iter()
            .position(|(_, dt, v)| !c.update(*dt, v).alarm && v[1] == 0.0)
            .map(|k| k as f64 * 0.0025)
            .unwrap();
        assert!(end - 0.3 <= h / nu + 0.003, "alarm over at {end} s");
    }

    #[test]
    fn alarm_starts_counts_each_episode_once() {
        let mut z = Vec::new();
        // Each episode leaves S at its cap, 0.02 σ·s, which the drift brings under h in 4 updates.
        for k in 0..400u64 {
            let v = if (100..120).contains(&k) || (300..320).contains(&k) {
                20.0
            } else {
                0.0
            };
            z.push((k, 0.001, [v, 0.0, 0.0]));
        }
        assert_eq!(alarm_starts(3.0, 0.01, z), vec![100, 300]);
    }
}
