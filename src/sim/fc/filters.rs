//! The filters ArduPilot's controllers use (libraries/Filter: LowPassFilter, LowPassFilter2p).

use std::f64::consts::PI;

/// `calc_lowpass_alpha_dt`: first-order alpha for cutoff `hz` (0 or less: no filtering).
pub fn lowpass_alpha(dt_s: f64, hz: f64) -> f64 {
    if hz <= 0.0 || dt_s <= 0.0 {
        return 1.0;
    }
    let rc = 1.0 / (2.0 * PI * hz);
    dt_s / (dt_s + rc)
}

/// First-order low-pass.
#[derive(Clone, Copy, Debug, Default)]
pub struct LowPass {
    value: f64,
    primed: bool,
}

impl LowPass {
    pub fn apply(&mut self, x: f64, dt_s: f64, hz: f64) -> f64 {
        if !self.primed {
            self.value = x;
            self.primed = true;
        } else {
            self.value += lowpass_alpha(dt_s, hz) * (x - self.value);
        }
        self.value
    }

    pub fn reset(&mut self, x: f64) {
        self.value = x;
        self.primed = true;
    }

    pub fn value(&self) -> f64 {
        self.value
    }
}

/// Second-order Butterworth low-pass as DigitalBiquadFilter (the INS gyro/accel filters).
#[derive(Clone, Copy, Debug)]
pub struct Biquad {
    b0: f64,
    b1: f64,
    b2: f64,
    a1: f64,
    a2: f64,
    d1: f64,
    d2: f64,
    primed: bool,
    pass: bool,
}

impl Biquad {
    pub fn new(sample_hz: f64, cutoff_hz: f64) -> Biquad {
        if cutoff_hz <= 0.0 || sample_hz <= 0.0 {
            return Biquad {
                b0: 1.0,
                b1: 0.0,
                b2: 0.0,
                a1: 0.0,
                a2: 0.0,
                d1: 0.0,
                d2: 0.0,
                primed: true,
                pass: true,
            };
        }
        let fr = sample_hz / cutoff_hz;
        let ohm = (PI / fr).tan();
        let c = 1.0 + 2.0 * (PI / 4.0).cos() * ohm + ohm * ohm;
        let b0 = ohm * ohm / c;
        Biquad {
            b0,
            b1: 2.0 * b0,
            b2: b0,
            a1: 2.0 * (ohm * ohm - 1.0) / c,
            a2: (1.0 - 2.0 * (PI / 4.0).cos() * ohm + ohm * ohm) / c,
            d1: 0.0,
            d2: 0.0,
            primed: false,
            pass: false,
        }
    }

    pub fn apply(&mut self, x: f64) -> f64 {
        if self.pass {
            return x;
        }
        if !self.primed {
            // Start at steady state on the first sample, as ArduPilot's reset(value) does.
            let d = x / (1.0 + self.a1 + self.a2);
            self.d1 = d;
            self.d2 = d;
            self.primed = true;
        }
        let d0 = x - self.d1 * self.a1 - self.d2 * self.a2;
        let y = d0 * self.b0 + self.d1 * self.b1 + self.d2 * self.b2;
        self.d2 = self.d1;
        self.d1 = d0;
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn biquad_passes_dc_and_cuts_high_frequency() {
        let mut f = Biquad::new(400.0, 20.0);
        let mut y = 0.0;
        for _ in 0..400 {
            y = f.apply(1.0);
        }
        assert!((y - 1.0).abs() < 1e-9);
        let mut f = Biquad::new(400.0, 20.0);
        let mut peak: f64 = 0.0;
        for k in 0..800 {
            let x = if k % 2 == 0 { 1.0 } else { -1.0 };
            let y = f.apply(x);
            if k > 400 {
                peak = peak.max(y.abs());
            }
        }
        assert!(peak < 0.01, "{peak}");
    }
}
