//! Scripted motor failures: what η_i(t) (paper eq. 4) is at each moment.

use crate::model::MAX_MOTORS;

/// How a failed motor behaves while its event is active.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FailureKind {
    /// No thrust at all (η = 0).
    Complete,
    /// Thrust scaled by `effectiveness` ∈ [0, 1] (a damaged propeller, a weak ESC).
    Partial { effectiveness: f64 },
    /// Alternates between `effectiveness` (for `duty` of each period) and full thrust.
    Intermittent {
        effectiveness: f64,
        period_s: f64,
        duty: f64,
    },
    /// ArduPilot SITL's SIM_ENGINE_FAIL/SIM_ENGINE_MUL: the PWM above 1000 µs is scaled by
    /// `multiplier` before the motor sees it (libraries/AP_HAL_SITL/SITL_State.cpp). η then
    /// depends on the command; "50 %" in SITL is not half thrust.
    PwmMultiplier { multiplier: f64 },
    /// A motor that cannot reach its commanded speed (a weak ESC or motor, not the
    /// propeller): it turns only as fast as `effectiveness` of the commanded thrust needs, so
    /// ESC rpm reads the loss, unlike `Partial` (a damaged propeller at full speed).
    Slowed { effectiveness: f64 },
}

/// One failure of one motor from `start_s` until `end_s` (recovery), or for good.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FailureEvent {
    /// ArduPilot motor number, 1-based.
    pub motor: u8,
    pub start_s: f64,
    pub end_s: Option<f64>,
    pub kind: FailureKind,
}

impl FailureEvent {
    pub fn complete(motor: u8, start_s: f64, end_s: Option<f64>) -> Self {
        FailureEvent {
            motor,
            start_s,
            end_s,
            kind: FailureKind::Complete,
        }
    }

    pub fn partial(motor: u8, effectiveness: f64, start_s: f64, end_s: Option<f64>) -> Self {
        FailureEvent {
            motor,
            start_s,
            end_s,
            kind: FailureKind::Partial { effectiveness },
        }
    }

    fn active(&self, t_s: f64) -> bool {
        t_s >= self.start_s && self.end_s.is_none_or(|e| t_s < e)
    }

    fn index(&self) -> Option<usize> {
        let i = (self.motor as usize).checked_sub(1)?;
        (i < MAX_MOTORS).then_some(i)
    }
}

/// The failure script of one flight.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FailureScript {
    events: Vec<FailureEvent>,
}

impl FailureScript {
    pub fn new(events: Vec<FailureEvent>) -> Self {
        FailureScript { events }
    }

    pub fn push(&mut self, e: FailureEvent) {
        self.events.push(e);
    }

    pub fn events(&self) -> &[FailureEvent] {
        &self.events
    }

    /// Ends, at `t_s`, every event still open then whose kind `which` selects.
    pub fn end_active(&mut self, t_s: f64, which: impl Fn(&FailureKind) -> bool) {
        for e in &mut self.events {
            if e.active(t_s) && which(&e.kind) {
                e.end_s = Some(t_s);
            }
        }
    }

    /// Thrust scale per motor at `t_s` from the thrust-scaling kinds (1 where none is active).
    pub fn thrust_scale(&self, t_s: f64, out: &mut [f64; MAX_MOTORS]) {
        *out = [1.0; MAX_MOTORS];
        for e in &self.events {
            let Some(i) = e.index() else { continue };
            if !e.active(t_s) {
                continue;
            }
            let s = match e.kind {
                FailureKind::Complete => 0.0,
                FailureKind::Partial { effectiveness } => effectiveness.clamp(0.0, 1.0),
                FailureKind::Intermittent {
                    effectiveness,
                    period_s,
                    duty,
                } => {
                    let phase = ((t_s - e.start_s) / period_s.max(1e-6)).fract();
                    if phase < duty {
                        effectiveness.clamp(0.0, 1.0)
                    } else {
                        1.0
                    }
                }
                FailureKind::PwmMultiplier { .. } | FailureKind::Slowed { .. } => 1.0,
            };
            out[i] *= s;
        }
    }

    /// Thrust fraction each slowed motor is held to at `t_s` (1 where none is active).
    pub fn slowed(&self, t_s: f64, out: &mut [f64; MAX_MOTORS]) {
        *out = [1.0; MAX_MOTORS];
        for e in &self.events {
            let Some(i) = e.index() else { continue };
            if let FailureKind::Slowed { effectiveness } = e.kind {
                if e.active(t_s) {
                    out[i] *= effectiveness.clamp(0.0, 1.0);
                }
            }
        }
    }

    /// PWM multiplier per motor at `t_s` (1 where none is active).
    pub fn pwm_multiplier(&self, t_s: f64, out: &mut [f64; MAX_MOTORS]) {
        *out = [1.0; MAX_MOTORS];
        for e in &self.events {
            let Some(i) = e.index() else { continue };
            if let FailureKind::PwmMultiplier { multiplier } = e.kind {
                if e.active(t_s) {
                    out[i] *= multiplier.clamp(0.0, 1.0);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn complete_partial_intermittent_and_recovery() {
        let s = FailureScript::new(vec![
            FailureEvent::complete(6, 1.0, Some(2.0)),
            FailureEvent::partial(2, 0.5, 0.0, None),
            FailureEvent {
                motor: 3,
                start_s: 0.0,
                end_s: None,
                kind: FailureKind::Intermittent {
                    effectiveness: 0.0,
                    period_s: 1.0,
                    duty: 0.25,
                },
            },
        ]);
        let mut eta = [0.0; MAX_MOTORS];
        s.thrust_scale(0.5, &mut eta);
        assert_eq!((eta[5], eta[1], eta[2]), (1.0, 0.5, 1.0));
        s.thrust_scale(1.1, &mut eta);
        assert_eq!((eta[5], eta[2]), (0.0, 0.0));
        s.thrust_scale(2.0, &mut eta);
        assert_eq!(eta[5], 1.0, "recovered at end_s");
    }
}
