//! Failure identification events: a motor's η̂ (before eq. 24) crossing ζ, one way or the other,
//! confirmed once the crossing has held. The pipeline owns the detector; replay, the bridge's
//! STATUSTEXT and the demo read its events.

use crate::allocate::ActuationMatrix;
use crate::model::MAX_MOTORS;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum EventKind {
    Identified,
    Cleared,
}

/// A motor's effectiveness estimate crossing ζ (eq. 24's "healthy" threshold) one way or the other.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct IdentificationEvent {
    /// ArduPilot motor number, 1-based.
    pub motor: usize,
    pub kind: EventKind,
    /// When the crossing began: the earliest the estimate showed it.
    pub time_boot_ms: u64,
    /// When it was confirmed (held for `confirm_ms`): the moment the bridge acts on it and
    /// reports it, so the time-to-identification a flight sees.
    pub confirmed_ms: u64,
    /// The optimiser's η̂ (before eq. 24 shaping) at that moment.
    pub effectiveness: f64,
}

/// Tracks which motors are below ζ and turns crossings into events. A crossing counts once
/// it has held for `confirm_ms`: a motor coming back to life shakes its neighbours' estimates
/// for a few updates, and an operator must not be told of a failure that lasted 10 ms.
#[derive(Clone, Debug)]
pub struct EventDetector {
    zeta: f64,
    confirm_ms: u64,
    /// Within `settle_ms` of another motor's identification, a new one needs η̂ below this.
    second_threshold: f64,
    settle_ms: u64,
    /// Within `settle_ms`, a crossing of ζ not below `second_threshold` is confirmed after this.
    second_hold_ms: u64,
    last_identified_ms: Option<u64>,
    degraded: [bool; MAX_MOTORS],
    /// Since when the estimate has been on the other side of ζ, if it has.
    crossing_since_ms: [Option<u64>; MAX_MOTORS],
    /// Since when it has been below `second_threshold`, if it has.
    deep_since_ms: [Option<u64>; MAX_MOTORS],
    /// Since when a crossing has stood outside a balanced pattern without a break: one that
    /// began in a balanced pattern must then hold `confirm_ms` on its own.
    unbalanced_since_ms: [Option<u64>; MAX_MOTORS],
    /// Each motor's [roll, pitch] moment per unit of effectiveness (B0's rows 1 and 2).
    moment_columns: [[f64; 2]; MAX_MOTORS],
    /// A crossing whose loss pattern is balanced in roll and pitch is confirmed after this.
    balanced_hold_ms: u64,
    /// Since when the estimates have been in doubt, if they are.
    doubted_since_ms: Option<u64>,
    /// How long estimates in doubt are waited out before they are observed regardless.
    doubt_wait_ms: u64,
    /// How long a deep crossing must hold after the detection stage alarmed: where the
    /// young-sums test holds, and where it does not.
    fast_confirm_ms: u64,
    fast_confirm_at_speed_ms: u64,
    /// The last estimate at which the detection stage was alarmed.
    alarm_ms: Option<u64>,
    /// The last estimate that was in doubt: a crossing begun before it is not fast.
    doubt_ms: Option<u64>,
}

/// How long a crossing of ζ must hold before it is an event.
pub const DEFAULT_CONFIRM_MS: u64 = 50;

/// How long after an identification a further one needs stronger evidence.
pub const DEFAULT_SETTLE_MS: u64 = 1000;

/// That evidence: η̂ below this fraction of ξ. The deepest transient dips of healthy rotors in
/// the Monte-Carlo campaign were 0.39 and 0.40 (ξ = 0.45); a second complete failure reads ~0.
pub const SECOND_FAILURE_XI_FRACTION: f64 = 0.5;

/// A crossing of ζ that stays above that evidence is still a second failure once it holds this
/// long. The transient dips of healthy rotors last 100–120 ms; two rotors failing together at
/// half thrust read ~0.5 each, and the second waited the whole `DEFAULT_SETTLE_MS` to be named
/// (1.26 s after the onset in tests/estimate_pair_table.rs, against 0.24 s for the estimate).
pub const DEFAULT_SECOND_HOLD_MS: u64 = 300;

/// How long a loss pattern balanced in roll and pitch must hold. Such a pattern (a quad-X's
/// opposite rotors, which share a spin, or a hexa-X's, which do not) is seen through the thrust
/// and yaw rows alone, the two a gust and a yaw manoeuvre load most, and it upsets no attitude,
/// so nothing is lost by waiting. Ten minutes of aggressive flight on SITL's quad-X in 5 m/s of
/// gusty wind (tests/sitl_quad_nominal.rs) read its motors 1 and 2 below ζ in the same turn of
/// every run, a 17 N thrust shortfall (after φâ) as the nose swung: for 73, 80 and 135 ms in
/// three runs, and the bridge named them in two of four.
pub const DEFAULT_BALANCED_HOLD_MS: u64 = 300;

/// A loss pattern counts as balanced when its net roll and pitch moment is under this fraction
/// of the moment that the largest single loss in it would make alone. One dead rotor and its neighbour's
/// transient dip stay unbalanced (a dip of 0.6 leaves 0.4 of the moment).
pub const BALANCED_FRACTION: f64 = 0.25;

/// How long the bridge waits out estimates in doubt (`Estimate::doubted`) before it observes
/// them as if they were not. A doubt turns ambiguous after 0.15 s of the same named set
/// (estimate/effectiveness.rs `DOUBT_HOLD_S`) or ends; this bounds a doubt whose named set
/// keeps changing, which would otherwise keep a real failure from the mixer.
pub const DEFAULT_DOUBT_WAIT_MS: u64 = 300;

/// How long a deep crossing (below ξ·`SECOND_FAILURE_XI_FRACTION`) must hold while the
/// detection stage (estimate/detect.rs) is alarmed. Healthy rotors' transient dips stay above
/// that depth (0.39–0.40 at ξ = 0.45), and the alarm says the wrench has left what the model
/// explains: the full `DEFAULT_CONFIRM_MS` would only delay a dead rotor's table. At 15 and
/// 18 ms, 3 + 4 at 50 % in hover without rpm was confirmed as motor 8 before the doubt caught it
/// (tests/estimate_pair_table.rs). That wait is for the young-sums test's doubt
/// (estimate/effectiveness.rs `YOUNG_S`), which holds only below `SLOW_AIRSPEED_MPS`.
pub const DEFAULT_FAST_CONFIRM_MS: u64 = 20;

/// The same where the young-sums test does not hold (at speed): nothing is waited for there but
/// the depth. In the outboard scenario (7.5 m/s) the peak roll and pitch went from 3.63 / 3.63°
/// at 20 ms to 3.33 / 3.58° (Omniscient 1.81 / 1.84°); at 10 ms 3.31 / 3.56° with yaw 2.30°
/// against 2.23°. The pair table without rpm is the same at 10, 15 and 20 ms.
pub const DEFAULT_FAST_CONFIRM_AT_SPEED_MS: u64 = 15;

/// The detection stage's word on one estimate, as the fast confirmation takes it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Alarm {
    /// The detection stage (estimate/detect.rs) is alarmed.
    pub raised: bool,
    /// The young-sums test holds (`Estimate::young_test`): a fast confirmation waits
    /// `fast_confirm_ms`, otherwise `fast_confirm_at_speed_ms`.
    pub young_test: bool,
}

/// How long an alarm of the detection stage counts for the fast confirmation. On the embedded
/// vehicle the alarm can clear, as η̂ explains the wrench, before a dead rotor's η̂ is deep (the
/// campaign: η̂ 0.22 falling to 0.16 with the alarm down).
pub const ALARM_MEMORY_MS: u64 = 150;

impl EventDetector {
    pub fn new(zeta: f64, confirm_ms: u64) -> Self {
        EventDetector {
            zeta,
            confirm_ms,
            second_threshold: zeta,
            settle_ms: 0,
            second_hold_ms: u64::MAX,
            last_identified_ms: None,
            degraded: [false; MAX_MOTORS],
            crossing_since_ms: [None; MAX_MOTORS],
            deep_since_ms: [None; MAX_MOTORS],
            unbalanced_since_ms: [None; MAX_MOTORS],
            moment_columns: [[0.0; 2]; MAX_MOTORS],
            balanced_hold_ms: 0,
            doubted_since_ms: None,
            doubt_wait_ms: 0,
            fast_confirm_ms: u64::MAX,
            fast_confirm_at_speed_ms: u64::MAX,
            alarm_ms: None,
            doubt_ms: None,
        }
    }

    /// The detector as the bridge runs it for the vehicle whose actuation matrix is `b0`:
    /// confirmation over `confirm_ms`, the second-failure rule (below
    /// ξ·`SECOND_FAILURE_XI_FRACTION`, or held `DEFAULT_SECOND_HOLD_MS`, for
    /// `DEFAULT_SETTLE_MS` after an identification), and `DEFAULT_BALANCED_HOLD_MS` for a loss
    /// pattern balanced in roll and pitch.
    pub fn as_bridge_runs_it(zeta: f64, xi: f64, confirm_ms: u64, b0: &ActuationMatrix) -> Self {
        let columns: Vec<[f64; 2]> = b0.column_iter().map(|c| [c[1], c[2]]).collect();
        EventDetector::new(zeta, confirm_ms)
            .with_second_failure_threshold(xi * SECOND_FAILURE_XI_FRACTION, DEFAULT_SETTLE_MS)
            .with_second_failure_hold(DEFAULT_SECOND_HOLD_MS)
            .with_balanced_hold(&columns, DEFAULT_BALANCED_HOLD_MS)
            .with_doubt_wait(DEFAULT_DOUBT_WAIT_MS)
            .with_fast_confirm(DEFAULT_FAST_CONFIRM_MS, DEFAULT_FAST_CONFIRM_AT_SPEED_MS)
    }

    /// A crossing below the second-failure threshold
    /// ([`EventDetector::with_second_failure_threshold`]) is confirmed after `ms` within
    /// `ALARM_MEMORY_MS` of an alarm of the detection stage ([`EventDetector::observe_estimate`]'s
    /// `alarm`), outside the settling after an identification; after `at_speed_ms` where the
    /// young-sums test does not hold ([`Alarm::young_test`]).
    pub fn with_fast_confirm(mut self, ms: u64, at_speed_ms: u64) -> Self {
        self.fast_confirm_ms = ms;
        self.fast_confirm_at_speed_ms = at_speed_ms;
        self
    }

    /// Estimates in doubt are waited out for up to `wait_ms` (0: not at all) by
    /// [`EventDetector::observe_estimate`].
    pub fn with_doubt_wait(mut self, wait_ms: u64) -> Self {
        self.doubt_wait_ms = wait_ms;
        self
    }

    /// A crossing of ζ while the motors below ζ, weighted by what each lost, make (nearly) no
    /// net roll or pitch moment is confirmed only once it has held `hold_ms`. `moment_columns`:
    /// each motor's [roll, pitch] moment per unit of effectiveness, in motor order. `hold_ms` 0
    /// turns the rule off.
    pub fn with_balanced_hold(mut self, moment_columns: &[[f64; 2]], hold_ms: u64) -> Self {
        for (slot, c) in self.moment_columns.iter_mut().zip(moment_columns) {
            *slot = *c;
        }
        self.balanced_hold_ms = hold_ms;
        self
    }

    /// Whether the motors below ζ in `eta_raw` lose thrust in a pattern without a roll or
    /// pitch signature of its own (`BALANCED_FRACTION`).
    fn balanced(&self, eta_raw: &[f64]) -> bool {
        let (mut net, mut largest) = ([0.0f64; 2], 0.0f64);
        for (&e, c) in eta_raw.iter().zip(&self.moment_columns) {
            if !(e < self.zeta) {
                continue;
            }
            let loss = (1.0 - e).clamp(0.0, 1.0);
            net[0] += loss * c[0];
            net[1] += loss * c[1];
            largest = largest.max(loss * c[0].hypot(c[1]));
        }
        largest > 0.0 && net[0].hypot(net[1]) < BALANCED_FRACTION * largest
    }

    /// For `settle_ms` after a motor is identified, another one is identified only below
    /// `threshold` (below ξ, eq. 24's "failed" level) instead of ζ. Why: a rotor's failure
    /// transient shakes the estimates of the rotors that share its thrust and yaw columns (the
    /// opposite rotor of the same spin on its diagonal): in the Monte-Carlo campaign motor 3
    /// failing at 3 m/s put motor 6 at 0.39 for ~100 ms, motor 4 at 10 m/s motor 5 at 0.40 for
    /// ~120 ms. A second complete failure falls to ~0 anyway; a second partial one is reported
    /// once the first has settled. The allocation is not gated: it follows η̂ throughout.
    pub fn with_second_failure_threshold(mut self, threshold: f64, settle_ms: u64) -> Self {
        self.second_threshold = threshold.min(self.zeta);
        self.settle_ms = settle_ms;
        self
    }

    /// Within `settle_ms`, a crossing of ζ that does not reach the second-failure threshold is
    /// confirmed once it has held `hold_ms` (from when it began), not only after the settling.
    pub fn with_second_failure_hold(mut self, hold_ms: u64) -> Self {
        self.second_hold_ms = hold_ms;
        self
    }

    /// Drops every crossing not yet confirmed: the estimate in between could not be acted on
    /// (it was ambiguous), so the time it spent there does not count towards `confirm_ms`.
    pub fn forget_pending(&mut self) {
        self.crossing_since_ms = [None; MAX_MOTORS];
        self.deep_since_ms = [None; MAX_MOTORS];
        self.unbalanced_since_ms = [None; MAX_MOTORS];
    }

    /// One estimate as the bridge takes it. An ambiguous one is not acted on, and drops the
    /// pending crossings ([`EventDetector::forget_pending`]). One in doubt (another set of
    /// motors fits clearly better, and within 0.15 s the estimate turns ambiguous or the doubt
    /// ends) is waited out, for at most `doubt_wait_ms`: its crossings are followed but not
    /// confirmed, and those that have held are confirmed when the doubt ends (without rpm,
    /// 3 + 4 at 70 % in hover named motor 8 alone 40 ms before the doubt turned ambiguous, and
    /// the bridge reported it). Any other is observed. `alarm`: the detection stage's
    /// (estimate/detect.rs); a deep crossing within `ALARM_MEMORY_MS` of one is confirmed
    /// after the fast confirmation's time ([`EventDetector::with_fast_confirm`]).
    // The estimate's fields as the bridge takes them, one argument each: the replay and the
    // tests pass them from rows that are not `Estimate`s.
    #[allow(clippy::too_many_arguments)]
    pub fn observe_estimate(
        &mut self,
        time_boot_ms: u64,
        eta_raw: &[f64],
        rpm_eta_max: &[f64],
        ambiguous: bool,
        doubted: bool,
        alarm: Alarm,
        out: &mut Vec<IdentificationEvent>,
    ) {
        if ambiguous {
            self.doubted_since_ms = None;
            self.forget_pending();
            return;
        }
        let waiting = doubted && {
            let since = *self.doubted_since_ms.get_or_insert(time_boot_ms);
            time_boot_ms < since.saturating_add(self.doubt_wait_ms)
        };
        if !doubted {
            self.doubted_since_ms = None;
        }
        if alarm.raised {
            self.alarm_ms = Some(time_boot_ms);
        }
        if doubted {
            self.doubt_ms = Some(time_boot_ms);
        }
        let fast_ms = self
            .alarm_ms
            .is_some_and(|a| time_boot_ms <= a.saturating_add(ALARM_MEMORY_MS))
            .then_some(if alarm.young_test {
                self.fast_confirm_ms
            } else {
                self.fast_confirm_at_speed_ms
            });
        self.track(time_boot_ms, eta_raw, rpm_eta_max, !waiting, fast_ms, out);
    }

    pub fn is_degraded(&self, motor_index: usize) -> bool {
        self.degraded.get(motor_index).copied().unwrap_or(false)
    }

    /// Feeds one estimate; events are stamped with the time the crossing began.
    pub fn observe(
        &mut self,
        time_boot_ms: u64,
        eta_raw: &[f64],
        out: &mut Vec<IdentificationEvent>,
    ) {
        self.observe_with_rpm(time_boot_ms, eta_raw, &[], out);
    }

    /// As [`EventDetector::observe`], with the ceilings ESC rpm put on η̂ at this estimate
    /// (`RpmCeiling::eta_max`, +∞ or absent where rpm said nothing). A motor whose rpm alone
    /// puts it below ζ is proven: its crossing does not wait out the balanced-pattern hold,
    /// since the evidence the hold waits for is not the thrust and yaw rows'.
    pub fn observe_with_rpm(
        &mut self,
        time_boot_ms: u64,
        eta_raw: &[f64],
        rpm_eta_max: &[f64],
        out: &mut Vec<IdentificationEvent>,
    ) {
        self.track(time_boot_ms, eta_raw, rpm_eta_max, true, None, out);
    }

    /// Follows the crossings; confirms those that have held only if `may_confirm`. `fast_ms`:
    /// how long a deep crossing must hold, just after an alarm.
    fn track(
        &mut self,
        time_boot_ms: u64,
        eta_raw: &[f64],
        rpm_eta_max: &[f64],
        may_confirm: bool,
        fast_ms: Option<u64>,
        out: &mut Vec<IdentificationEvent>,
    ) {
        let settling = self
            .last_identified_ms
            .is_some_and(|t| time_boot_ms < t + self.settle_ms);
        let balanced = self.balanced_hold_ms > 0 && self.balanced(eta_raw);
        for (i, &e) in eta_raw.iter().enumerate().take(MAX_MOTORS) {
            let below = e < self.zeta;
            if below == self.degraded[i] {
                self.crossing_since_ms[i] = None;
                self.deep_since_ms[i] = None;
                self.unbalanced_since_ms[i] = None;
                continue;
            }
            let since = *self.crossing_since_ms[i].get_or_insert(time_boot_ms);
            let unbalanced_since = if balanced {
                self.unbalanced_since_ms[i] = None;
                None
            } else {
                Some(*self.unbalanced_since_ms[i].get_or_insert(time_boot_ms))
            };
            let held = |from: u64, ms: u64| time_boot_ms >= from.saturating_add(ms);
            let deep = if !self.degraded[i] && e < self.second_threshold {
                Some(*self.deep_since_ms[i].get_or_insert(time_boot_ms))
            } else {
                self.deep_since_ms[i] = None;
                None
            };
            // A deep crossing just after an alarm is a rotor failing, not a transient dip; one
            // that has been in doubt waits the usual time (hover, 3 + 4 at 50 %: motor 8 was
            // named as the doubt lifted for one update).
            let fresh = self.doubt_ms.is_none_or(|d| d < since);
            let confirm_ms = match fast_ms {
                Some(fast) if !settling && fresh && deep.is_some() => self.confirm_ms.min(fast),
                _ => self.confirm_ms,
            };
            let confirmed = if settling && !self.degraded[i] {
                // The evidence a second failure needs: deep for `confirm_ms`, or below ζ for
                // longer than a healthy rotor's transient dip.
                deep.is_some_and(|d| held(d, self.confirm_ms)) || held(since, self.second_hold_ms)
            } else {
                held(since, confirm_ms)
            };
            let proven = rpm_eta_max.get(i).is_some_and(|&c| c < self.zeta);
            let confirmed = may_confirm
                && confirmed
                && (self.degraded[i]
                    || proven
                    || held(since, self.balanced_hold_ms)
                    // Its partner of a balanced pattern recovered first (SITL quad, a gust in a
                    // turn: motors 1 and 2 at 0.47–0.75 for 50 ms, then motor 1 alone at 0.748).
                    || unbalanced_since.is_some_and(|u| held(u, confirm_ms)));
            if confirmed {
                self.degraded[i] = below;
                self.crossing_since_ms[i] = None;
                self.deep_since_ms[i] = None;
                self.unbalanced_since_ms[i] = None;
                let kind = if below {
                    self.last_identified_ms = Some(time_boot_ms);
                    EventKind::Identified
                } else {
                    EventKind::Cleared
                };
                out.push(IdentificationEvent {
                    motor: i + 1,
                    kind,
                    time_boot_ms: since,
                    confirmed_ms: time_boot_ms,
                    effectiveness: e,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ZETA: f64 = 0.75;
    const XI: f64 = 0.45;

    /// Eight rotors 45° apart, motor i+1 at (i·45)°: motors 1 and 5 are opposite.
    fn ring_b0() -> ActuationMatrix {
        ActuationMatrix::from_fn(8, |r, i| {
            let a = (i as f64 * 45.0).to_radians();
            [1.0, -a.sin(), a.cos(), 0.0][r]
        })
    }

    fn bridge_detector() -> EventDetector {
        EventDetector::as_bridge_runs_it(ZETA, XI, DEFAULT_CONFIRM_MS, &ring_b0())
    }

    /// A dead rotor's crossing just after an alarm: confirmed in `DEFAULT_FAST_CONFIRM_MS` where
    /// the young-sums test holds, in `DEFAULT_FAST_CONFIRM_AT_SPEED_MS` where it does not, and
    /// in `DEFAULT_CONFIRM_MS` without an alarm.
    #[test]
    fn a_deep_crossing_after_an_alarm_is_confirmed_sooner_and_sooner_still_at_speed() {
        let confirmed_after = |raised: bool, young_test: bool| {
            let mut d = bridge_detector();
            let mut out = Vec::new();
            for t in (0..1500).step_by(5) {
                let mut e = [1.0; 8];
                if t >= 1000 {
                    e[0] = 0.1;
                }
                let alarm = Alarm {
                    raised: raised && (990..1100).contains(&t),
                    young_test,
                };
                d.observe_estimate(t, &e, &[], false, false, alarm, &mut out);
            }
            assert_eq!(out.len(), 1, "{out:?}");
            assert_eq!((out[0].motor, out[0].time_boot_ms), (1, 1000));
            out[0].confirmed_ms - 1000
        };
        assert_eq!(confirmed_after(true, true), DEFAULT_FAST_CONFIRM_MS);
        assert_eq!(
            confirmed_after(true, false),
            DEFAULT_FAST_CONFIRM_AT_SPEED_MS
        );
        assert_eq!(confirmed_after(false, false), DEFAULT_CONFIRM_MS);
    }

    /// A crossing made while the estimate is in doubt is confirmed only once the doubt ends,
    /// stamped with its own start; one whose doubt outlasts `DEFAULT_DOUBT_WAIT_MS` is
    /// confirmed then; an ambiguity after a doubt drops it.
    #[test]
    fn a_crossing_waits_out_a_doubt_for_a_bounded_time() {
        let fly = |doubt_until: u64, ambiguous_from: Option<u64>| {
            let mut d = bridge_detector();
            let mut out = Vec::new();
            for t in (0..2000).step_by(5) {
                let mut e = [1.0; 8];
                if t >= 1000 {
                    e[0] = 0.4;
                }
                let doubted = (1000..doubt_until).contains(&t);
                let ambiguous = ambiguous_from.is_some_and(|a| (a..doubt_until + 50).contains(&t));
                d.observe_estimate(t, &e, &[], ambiguous, doubted, Alarm::default(), &mut out);
            }
            out
        };
        let ends = fly(1120, None);
        assert_eq!(ends.len(), 1, "{ends:?}");
        assert_eq!((ends[0].motor, ends[0].time_boot_ms), (1, 1000));
        assert_eq!(ends[0].confirmed_ms, 1120, "{ends:?}");
        let outlasts = fly(1900, None);
        assert_eq!(outlasts.len(), 1, "{outlasts:?}");
        assert_eq!(outlasts[0].confirmed_ms, 1000 + DEFAULT_DOUBT_WAIT_MS);
        // Ambiguous from 1100 to 1170: the crossing restarts after it, at 1170.
        let turned = fly(1120, Some(1100));
        assert_eq!(turned.len(), 1, "{turned:?}");
        assert_eq!(turned[0].time_boot_ms, 1170, "{turned:?}");
        // Without a doubt, the usual 50 ms.
        assert_eq!(fly(0, None)[0].confirmed_ms, 1050);
    }

    /// The events of 3 s of estimates every 5 ms, motor i reading `eta(t, i)`.
    fn run(eta: impl Fn(u64, usize) -> f64) -> Vec<IdentificationEvent> {
        let mut d = bridge_detector();
        let mut out = Vec::new();
        for t in (0..3000).step_by(5) {
            let e: Vec<f64> = (0..8).map(|i| eta(t, i)).collect();
            d.observe(t, &e, &mut out);
        }
        out
    }

    /// Motor 1 dies at 1000 ms (confirmed at 1050); from 1020 ms, while motor 1's crossing is
    /// still pending, motor 2 reads `second` for `for_ms`; an estimate every 5 ms for 3 s.
    fn events_with_second(second: f64, for_ms: u64) -> Vec<IdentificationEvent> {
        run(|t, i| match i {
            0 if t >= 1000 => 0.0,
            1 if (1020..1020 + for_ms).contains(&t) => second,
            _ => 1.0,
        })
    }

    /// The motors `events_with_second` identifies.
    fn second_reading(second: f64, for_ms: u64) -> Vec<usize> {
        events_with_second(second, for_ms)
            .iter()
            .filter(|e| e.kind == EventKind::Identified)
            .map(|e| e.motor)
            .collect()
    }

    #[test]
    fn a_healthy_rotors_transient_dip_is_not_a_second_failure() {
        // Shallower than ξ/2 and shorter than the hold: the dips the campaign measured.
        assert_eq!(second_reading(0.39, 120), vec![1]);
        assert_eq!(second_reading(0.5, DEFAULT_SECOND_HOLD_MS - 10), vec![1]);
    }

    #[test]
    fn a_second_failure_is_named_deep_at_once_or_shallow_once_it_holds() {
        assert_eq!(second_reading(0.1, 80), vec![1, 2]);
        assert_eq!(second_reading(0.5, DEFAULT_SECOND_HOLD_MS + 20), vec![1, 2]);
    }

    #[test]
    fn the_hold_counts_from_when_the_crossing_began() {
        // Motor 2 stays at 0.5 to the end.
        let out = events_with_second(0.5, 3000);
        let second = out.iter().find(|e| e.motor == 2).expect("motor 2 named");
        assert_eq!(second.time_boot_ms, 1020);
        assert_eq!(second.confirmed_ms, 1020 + DEFAULT_SECOND_HOLD_MS);
    }

    /// Opposite motors 1 and 5 read `level` together from 1000 ms for `for_ms`.
    fn balanced_pair(level: f64, for_ms: u64) -> Vec<IdentificationEvent> {
        run(|t, i| {
            if (i == 0 || i == 4) && (1000..1000 + for_ms).contains(&t) {
                level
            } else {
                1.0
            }
        })
    }

    #[test]
    fn a_balanced_pair_is_named_only_once_it_has_held_the_balanced_hold() {
        // 0.28, as SITL's quad-X read its motors 1 and 2 in a turn, for twice as long.
        assert!(balanced_pair(0.28, 150).is_empty());
        let out = balanced_pair(0.28, 1000);
        let named: Vec<_> = out.iter().map(|e| (e.motor, e.kind)).collect();
        assert_eq!(
            named[..2],
            [(1, EventKind::Identified), (5, EventKind::Identified)]
        );
        assert_eq!(out[0].confirmed_ms, 1000 + DEFAULT_BALANCED_HOLD_MS);
    }

    #[test]
    fn the_last_of_a_balanced_pair_holds_the_confirmation_on_its_own() {
        // SITL's quad-X in a gusty turn: motors 1 and 2 (here 1 and 5) below ζ together for
        // 50 ms, then motor 1 alone for 40 ms, just under ζ. Before, it was named at once: its
        // crossing had held the 50 ms.
        let dip = |ms_alone: u64| {
            run(|t, i| match i {
                0 | 4 if (1000..1050).contains(&t) => 0.5,
                0 if (1050..1050 + ms_alone).contains(&t) => 0.74,
                _ => 1.0,
            })
        };
        assert!(dip(40).is_empty(), "{:?}", dip(40));
        // Alone for longer than the confirmation, it is named then, not at once.
        let out = dip(200);
        assert_eq!((out[0].motor, out[0].kind), (1, EventKind::Identified));
        assert_eq!(out[0].confirmed_ms, 1050 + DEFAULT_CONFIRM_MS);
    }

    #[test]
    fn a_balanced_pair_that_rpm_proves_is_named_at_the_usual_confirmation() {
        let mut d = bridge_detector();
        let mut out = Vec::new();
        for t in (0..1500).step_by(5) {
            let failing = t >= 1000;
            // Motors 1 and 5 at 0.28, their rpm ceilings at 0.4; the others healthy.
            let pick = |failed: f64, healthy: f64| -> Vec<f64> {
                (0..8)
                    .map(|i| {
                        if failing && (i == 0 || i == 4) {
                            failed
                        } else {
                            healthy
                        }
                    })
                    .collect()
            };
            let (eta, rpm) = (pick(0.28, 1.0), pick(0.4, 1.1));
            d.observe_with_rpm(t, &eta, &rpm, &mut out);
        }
        assert_eq!(out.len(), 2, "{out:?}");
        assert!(out
            .iter()
            .all(|e| e.confirmed_ms == 1000 + DEFAULT_CONFIRM_MS));
    }

    #[test]
    fn a_dead_motor_with_its_opposite_dipping_is_named_at_the_usual_confirmation() {
        // Motor 5 dips to 0.6 with it: 0.4 of motor 1's moment is left, not balanced.
        let out = run(|t, i| match i {
            0 if t >= 1000 => 0.0,
            4 if t >= 1000 => 0.6,
            _ => 1.0,
        });
        let first = &out[0];
        assert_eq!((first.motor, first.kind), (1, EventKind::Identified));
        assert_eq!(first.confirmed_ms, 1000 + DEFAULT_CONFIRM_MS);
    }

    #[test]
    fn a_pair_next_to_each_other_is_not_balanced() {
        let out = run(|t, i| if i < 2 && t >= 1000 { 0.3 } else { 1.0 });
        assert_eq!(out.len(), 2);
        assert!(out
            .iter()
            .all(|e| e.confirmed_ms == 1000 + DEFAULT_CONFIRM_MS));
    }
}
