//! The residual-force feed-forward with its steady part washed out: −(φâ − φ̄)/m, where φ̄ is
//! φâ low-passed with time constant τ.
//!
//! Why: ArduCopter does not add an acceleration offset to its command as such.
//! AC_PosControl::update_offsets_NE shapes its offset state towards the offset target with a
//! jerk-limited kinematic shaper, and that state's velocity and position enter the targets, so
//! a steady offset becomes extra speed. On real SITL a steady drag feed-forward of 3 m/s² made
//! the vehicle fly a 6 m/s command at 8.3–10.4 m/s (docs/sitl.md). ArduCopter's own velocity
//! integrator already holds a steady force; what it cannot follow is a fast change, such as a
//! gust or the first second of a failure, and that is what passes through.

use nalgebra::Vector3;

#[derive(Clone, Debug)]
pub struct Washout {
    tau_s: f64,
    slow: Option<(u64, Vector3<f64>)>,
}

impl Washout {
    pub fn new(tau_s: f64) -> Self {
        Washout { tau_s, slow: None }
    }

    /// Feeds φâ at vehicle time `time_us`; returns φâ − φ̄. The first value after a reset is
    /// taken as steady, so a take-off starts from no feed-forward.
    pub fn step(&mut self, time_us: u64, force: Vector3<f64>) -> Vector3<f64> {
        let slow = match self.slow {
            Some((t, slow)) if time_us >= t => {
                let dt = (time_us - t) as f64 * 1e-6;
                slow + (force - slow) * (1.0 - (-dt / self.tau_s).exp())
            }
            _ => force,
        };
        self.slow = Some((time_us, slow));
        force - slow
    }

    pub fn reset(&mut self) {
        self.slow = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_steady_force_fades_and_a_step_passes_then_fades() {
        let mut w = Washout::new(2.0);
        let f = Vector3::new(-6.0, 0.0, 0.0);
        assert_eq!(w.step(0, f), Vector3::zeros());
        // A step of 3 N passes at once...
        let step = Vector3::new(-9.0, 0.0, 0.0);
        let first = w.step(10_000, step);
        assert!((first.x + 2.985).abs() < 1e-3, "{first}");
        // ...and is gone to e^-5 after five time constants at 100 Hz.
        let mut out = first;
        for k in 2..=1001 {
            out = w.step(k * 10_000, step);
        }
        assert!(out.norm() < 3.0 * (-5.0f64).exp() * 1.01, "{out}");
        w.reset();
        assert_eq!(w.step(20_000_000, step), Vector3::zeros());
    }
}
