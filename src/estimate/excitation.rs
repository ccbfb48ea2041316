//! Excitation for ambiguous identifications (docs/estimator.md, "Ambiguous failures").
//!
//! Some sets of rotors produce the same wrench when the command is steady: on the octocopter
//! the loss of motors 3+6 looks, in hover, exactly like the loss of 4+5. Eq. 23 then has no
//! unique minimiser however long the data, and the ℓ1 term picks among equals. The residual of
//! the two differs only through differential commands (roll and pitch moments), so while the
//! estimator reports an ambiguous identification the bridge adds a small horizontal
//! acceleration that turns at `frequency_hz` to the position controller's feed-forward: the
//! vehicle's tilt circles by about amplitude/g (6° at 1 m/s²), its position by
//! amplitude/(2πf)² (6 mm at 2 Hz), and the mixer's roll and pitch commands sweep every
//! direction, which separates any two such sets.

use nalgebra::Vector3;

use super::config::ExcitationConfig;

/// Turns the estimator's ambiguity flag into the excitation acceleration. One per vehicle.
#[derive(Clone, Debug)]
pub struct Excitation {
    cfg: ExcitationConfig,
    /// Start of the current excitation.
    started_us: Option<u64>,
    /// Last update that was ambiguous.
    ambiguous_us: u64,
    /// The current ambiguity outlasted `max_s`: no more excitation until it resolves.
    exhausted: bool,
}

impl Excitation {
    pub fn new(cfg: ExcitationConfig) -> Self {
        Excitation {
            cfg,
            started_us: None,
            ambiguous_us: 0,
            exhausted: false,
        }
    }

    /// Idle, as after a take-off.
    pub fn reset(&mut self) {
        self.started_us = None;
        self.exhausted = false;
    }

    /// Whether an excitation is running.
    pub fn active(&self) -> bool {
        self.started_us.is_some()
    }

    /// The NED acceleration to add to the feed-forward at `time_us`, m/s² (zero when idle).
    pub fn step(&mut self, time_us: u64, ambiguous: bool) -> Vector3<f64> {
        if !self.cfg.enabled {
            return Vector3::zeros();
        }
        if ambiguous {
            self.ambiguous_us = time_us;
            if self.started_us.is_none() && !self.exhausted {
                self.started_us = Some(time_us);
            }
        } else if self.started_us.is_none() {
            self.exhausted = false;
        }
        let Some(t0) = self.started_us else {
            return Vector3::zeros();
        };
        let s = |us: u64| us as f64 * 1e-6;
        let running_s = s(time_us.saturating_sub(t0));
        let since_ambiguous_s = s(time_us.saturating_sub(self.ambiguous_us));
        if running_s >= self.cfg.max_s {
            // Out of time: the identification stays ambiguous and the mixer nominal.
            self.started_us = None;
            self.exhausted = ambiguous;
            return Vector3::zeros();
        }
        if since_ambiguous_s >= self.cfg.hold_s {
            self.started_us = None;
            return Vector3::zeros();
        }
        // Ramp in, and out over the hold: a step in the offset would kick the attitude.
        let ramp_in = (running_s / self.cfg.ramp_s).min(1.0);
        let ramp_out = 1.0 - since_ambiguous_s / self.cfg.hold_s;
        let a = self.cfg.amplitude_mps2 * ramp_in.min(ramp_out);
        let phase = std::f64::consts::TAU * self.cfg.frequency_hz * running_s;
        Vector3::new(a * phase.cos(), a * phase.sin(), 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> ExcitationConfig {
        ExcitationConfig::default()
    }

    #[test]
    fn idle_without_ambiguity_and_when_disabled() {
        let mut e = Excitation::new(cfg());
        for k in 0..1000 {
            assert_eq!(e.step(k * 2500, false), Vector3::zeros());
        }
        let mut off = Excitation::new(ExcitationConfig {
            enabled: false,
            ..cfg()
        });
        assert_eq!(off.step(0, true), Vector3::zeros());
        assert_eq!(off.step(500_000, true), Vector3::zeros());
    }

    #[test]
    fn circles_at_the_amplitude_then_fades_out_over_the_hold() {
        let c = cfg();
        let mut e = Excitation::new(c.clone());
        let dt = 2500u64;
        let mut peak = 0.0f64;
        let mut angles = Vec::new();
        let mut t = 0;
        while t < 2_000_000 {
            let a = e.step(t, true);
            assert!(a.z == 0.0 && a.norm() <= c.amplitude_mps2 + 1e-12);
            if t as f64 * 1e-6 > c.ramp_s {
                assert!((a.norm() - c.amplitude_mps2).abs() < 1e-9);
                angles.push(a.y.atan2(a.x));
            }
            peak = peak.max(a.norm());
            t += dt;
        }
        assert!((peak - c.amplitude_mps2).abs() < 1e-9);
        // The direction sweeps the whole circle.
        let (lo, hi) = angles
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), &x| (l.min(x), h.max(x)));
        assert!(lo < -3.0 && hi > 3.0, "{lo} {hi}");
        // Ambiguity resolved: the amplitude falls to zero over hold_s, and stays there.
        let resolved = t;
        let mut last = f64::MAX;
        while t < resolved + (c.hold_s * 1e6) as u64 + 100_000 {
            let n = e.step(t, false).norm();
            assert!(n <= last + 1e-9 || n < 1e-9);
            last = n;
            t += dt;
        }
        assert_eq!(last, 0.0);
        assert!(!e.active());
    }

    #[test]
    fn gives_up_after_max_s_until_the_ambiguity_clears() {
        let c = cfg();
        let mut e = Excitation::new(c.clone());
        let dt = 10_000u64;
        let end = (c.max_s * 1e6) as u64;
        let mut t = 0;
        while t < end + 1_000_000 {
            let a = e.step(t, true);
            if t >= end {
                assert_eq!(a, Vector3::zeros(), "still exciting at {t} µs");
            }
            t += dt;
        }
        assert_eq!(e.step(t, false), Vector3::zeros());
        t += dt;
        // A new ambiguity starts a new excitation.
        e.step(t, true);
        assert!(e.active());
        assert!(e.step(t + 100_000, true).norm() > 0.0);
    }
}
