//! The demo's flight (`nfft demo`: one lap, motor 6 dead for 5 s on the first long leg, the
//! outdoor wind) as an evaluation flight: in process and in simulated time through the
//! bridge's own pipeline (`evaluate::fly`), so a test can compare estimators on it exactly.
//! It starts in a hover at 10 m instead of taking off, and models the Lua script's loop
//! (evaluate/mixer_script.rs) instead of running it over MAVLink.

use super::scenario::ScenarioConfig;
use crate::evaluate::{Controller, FlightSpec, Route};
use crate::sim::{FailureEvent, WindConfig};

/// Hover before the lap, s: the estimator starts from its prior, as the demo's climb lets it
/// settle for about as long before the rectangle.
pub const SETTLE_S: f64 = 8.0;

/// The demo's lap flown by `controller` in `wind`, with the noise and gusts of `seed`.
pub fn flight_spec(
    cfg: &ScenarioConfig,
    wind: WindConfig,
    seed: u64,
    controller: Controller,
) -> FlightSpec {
    FlightSpec {
        seed,
        controller,
        route: Route::Path(cfg.trajectory()),
        settle_s: SETTLE_S,
        route_s: cfg.lap_s(),
        failures: vec![FailureEvent::complete(
            cfg.failed_motor as u8,
            cfg.failure_at_s,
            Some(cfg.failure_at_s + cfg.failure_duration_s),
        )],
        wind,
        rpm: false,
    }
}
