//! Whether a demo flight showed anything: the demo refuses a vehicle its scenario cannot fly,
//! and fails, saying why, when the simulator fell behind its speed-up or the bridge never took
//! part, rather than print a table in which "nfft" is the baseline flown twice.

use super::scenario::ScenarioConfig;
use crate::model::script_frame::script_frame_of;
use crate::model::Vehicle;

/// The script layout (NFFT_FRAME) of a quad-X: it cannot hover on three rotors, so its demo is
/// the parachute lap.
const QUAD_X_FRAME_INDEX: u8 = 2;

/// The demo's flight for a vehicle file: the paper's lap for a frame that flies on after a
/// motor loss, the parachute lap for a quad-X; refused for a vehicle that is none of the
/// mixer script's layouts (the simulator could not install its nominal mixer).
pub fn scenario_for(vehicle: &Vehicle, path: &str) -> Result<ScenarioConfig, String> {
    match script_frame_of(vehicle) {
        Some(f) if f.index == QUAD_X_FRAME_INDEX => Ok(ScenarioConfig::parachute_lap()),
        Some(_) => Ok(ScenarioConfig::default()),
        None => Err(format!(
            "{path}: this vehicle ({} motors) is none of the mixer script's layouts (NFFT_FRAME: \
             octa plus, octa X, quad X, hexa X, with ArduPilot's motor order and spins), so the \
             simulator cannot install its nominal mixer",
            vehicle.motor_count()
        )),
    }
}

/// The simulator must reach this share of the requested speed-up; below it the bridge sees a
/// vehicle slower than the one the timings assume, and the run is not the one asked for.
pub const MIN_PACE_SHARE: f64 = 0.7;

/// Simulated and wall seconds of one flight, counted by the simulator from when it began
/// serving (building the vehicle and loading its scripts is not falling behind).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pace {
    pub sim_s: f64,
    pub wall_s: f64,
}

impl Pace {
    pub fn speedup(&self) -> f64 {
        if self.wall_s > 0.0 {
            self.sim_s / self.wall_s
        } else {
            0.0
        }
    }
}

/// Fails when the flight was cut short (`reached_s` of `planned_s` simulated seconds) or the
/// simulator ran well below `requested`.
pub fn kept_up(
    requested: f64,
    pace: Pace,
    (reached_s, planned_s): (f64, f64),
    label: &str,
) -> Result<(), String> {
    let reached = pace.speedup();
    let short = reached_s + 0.5 < planned_s;
    if short || reached < MIN_PACE_SHARE * requested {
        let cut = if short {
            format!(" and stopped at {reached_s:.1} of {planned_s:.0} simulated s")
        } else {
            String::new()
        };
        // Suggest a speed-up this machine did reach, with a margin.
        let suggest = (reached * MIN_PACE_SHARE).floor().max(1.0);
        return Err(format!(
            "the simulator could not keep up with --speedup {requested} in the {label} flight: \
             it ran at {reached:.1}x ({:.1} simulated s in {:.1} s){cut}; try --speedup {suggest} \
             or less",
            pace.sim_s, pace.wall_s
        ));
    }
    Ok(())
}

/// What the bridge did in the flight flown with it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BridgeActivity {
    pub estimates: u64,
    pub frames_sent: u64,
    /// Vehicle time of its first estimate, µs.
    pub first_estimate_us: Option<u64>,
    /// `--shadow`: it was to send the vehicle's script nothing.
    pub shadow: bool,
}

/// Fails when the bridge took no part in the failure: it never estimated, never sent a frame
/// (in shadow: sent one), or started only after the motor had failed.
pub fn bridge_ran(
    b: BridgeActivity,
    onset_us: Option<u64>,
    speedup: f64,
    wall_s: f64,
) -> Result<(), String> {
    let hint = format!(
        "at --speedup {speedup} the flight took {wall_s:.1} s of wall time, which may be less \
         than the bridge needs to connect and read the vehicle's parameters; try a lower --speedup"
    );
    if b.shadow && b.frames_sent > 0 {
        return Err(format!(
            "the bridge in shadow sent {} frames to the vehicle's script",
            b.frames_sent
        ));
    }
    if b.estimates == 0 || (b.frames_sent == 0 && !b.shadow) {
        return Err(format!(
            "the bridge never ran during the flight ({} estimates, {} frames sent to the \
             vehicle's script): {hint}",
            b.estimates, b.frames_sent
        ));
    }
    if let (Some(first), Some(onset)) = (b.first_estimate_us, onset_us) {
        if first > onset {
            return Err(format!(
                "the bridge started estimating at {:.1} s, after the motor failed at {:.1} s: {hint}",
                first as f64 * 1e-6,
                onset as f64 * 1e-6
            ));
        }
    }
    Ok(())
}

/// The summary's outcome line, in words.
pub fn outcome_words(
    identified: Option<usize>,
    isolation_s: Option<f64>,
    realloc_s: Option<f64>,
) -> String {
    let mut s = match (identified, isolation_s) {
        (Some(m), Some(t)) => format!("motor {m} identified, isolated {t:.3} s after onset"),
        (Some(m), None) => format!("motor {m} identified, never isolated"),
        (None, _) => "no failed motor identified".to_string(),
    };
    match realloc_s {
        Some(t) => s.push_str(&format!("; new mixer acked by Lua {t:.3} s after onset")),
        None => s.push_str("; no new mixer acked by Lua"),
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pace_below_the_share_or_a_short_flight_fails() {
        let ok = Pace {
            sim_s: 46.0,
            wall_s: 5.9,
        };
        assert!(kept_up(8.0, ok, (46.0, 46.0), "nfft").is_ok());
        let slow = Pace {
            sim_s: 46.0,
            wall_s: 2.0,
        };
        let e = kept_up(40.0, slow, (46.0, 46.0), "nfft").unwrap_err();
        assert!(e.contains("23.0x") && e.contains("--speedup 16"), "{e}");
        let cut = Pace {
            sim_s: 20.0,
            wall_s: 1.0,
        };
        assert!(kept_up(20.0, cut, (20.0, 46.0), "baseline")
            .unwrap_err()
            .contains("stopped at 20.0 of 46"));
    }

    #[test]
    fn a_bridge_that_never_ran_or_started_late_fails() {
        let idle = BridgeActivity::default();
        assert!(bridge_ran(idle, Some(1), 40.0, 1.2)
            .unwrap_err()
            .contains("never ran"));
        let late = BridgeActivity {
            estimates: 10,
            frames_sent: 5,
            first_estimate_us: Some(30_000_000),
            shadow: false,
        };
        assert!(bridge_ran(late, Some(20_000_000), 40.0, 1.2)
            .unwrap_err()
            .contains("after the motor failed"));
        let fine = BridgeActivity {
            first_estimate_us: Some(1_000_000),
            ..late
        };
        assert!(bridge_ran(fine, Some(20_000_000), 8.0, 6.0).is_ok());
        let quiet = BridgeActivity {
            frames_sent: 0,
            shadow: true,
            ..fine
        };
        assert!(bridge_ran(quiet, Some(20_000_000), 8.0, 6.0).is_ok());
        let loud = BridgeActivity {
            shadow: true,
            ..fine
        };
        assert!(bridge_ran(loud, Some(20_000_000), 8.0, 6.0)
            .unwrap_err()
            .contains("in shadow sent 5 frames"));
    }

    #[test]
    fn the_outcome_reads_as_words() {
        let s = outcome_words(Some(6), Some(0.182), Some(0.2));
        assert_eq!(
            s,
            "motor 6 identified, isolated 0.182 s after onset; new mixer acked by Lua 0.200 s after onset"
        );
        let s = outcome_words(None, None, None);
        assert!(!s.contains("None") && !s.contains("Some"), "{s}");
    }
}
