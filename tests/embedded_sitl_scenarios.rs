//! The real-SITL failure scenarios on the embedded vehicle (tests/embedded_twin): the same
//! acceptance as on SITL (tests/sitl_failures.rs), in simulated time, so a fresh clone with no
//! SITL still checks the embedded default against the bar the firmware is held to.

mod embedded_twin;

use embedded_twin::{fly_failure, Regime};
use nfft::evaluate::controller::Controller;

const YAW_FLOOR_DEG: f64 = 1.5;

#[test]
fn complete_failures_on_the_embedded_twin_of_the_sitl_octa() {
    let plan = [
        (1, Regime::Hover),
        (3, Regime::Hover),
        (6, Regime::Hover),
        (1, Regime::Forward),
        (3, Regime::Forward),
        (6, Regime::Forward),
    ];
    let mut problems = Vec::new();
    eprintln!("| motor | regime | isolation s (crossing) | mixer s | tilt ° nfft / base | yaw ° nfft / base | cross-track m nfft / base | alt m nfft |");
    for (motor, regime) in plan {
        let e = fly_failure(motor, regime, Controller::Nfft, 1);
        let b = fly_failure(motor, regime, Controller::Baseline, 1);
        let s = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.3}"));
        eprintln!(
            "| {motor} | {regime:?} | {} ({}) | {} | {:.1} / {:.1} | {:.1} / {:.1} | {:.2} / {:.2} | {:.2} |",
            s(e.isolation_s),
            s(e.crossing_s),
            s(e.mixer_s),
            e.tilt_deg,
            b.tilt_deg,
            e.yaw_deg,
            b.yaw_deg,
            e.cross_track_m,
            b.cross_track_m,
            e.altitude_m
        );
        let name = format!("motor {motor} {regime:?}");
        let mut check = |ok: bool, what: String| {
            if !ok {
                problems.push(format!("{name}: {what}"));
            }
        };
        check(
            e.isolation_s.is_some_and(|t| t <= 0.3),
            format!("identified after {}", s(e.isolation_s)),
        );
        check(
            e.mixer_s.is_some_and(|t| t <= 0.4),
            format!("mixer after {}", s(e.mixer_s)),
        );
        check(
            e.altitude_m <= 1.0,
            format!("altitude {:.2} m", e.altitude_m),
        );
        check(
            e.tilt_deg <= 0.8 * b.tilt_deg,
            format!("tilt {:.1}° against {:.1}°", e.tilt_deg, b.tilt_deg),
        );
        // Below 1.5° a yaw excursion is hover noise, not a failure's: the embedded baseline's
        // motor 6 at 6 m/s yaws 0.9° where SITL's yaws 2.8° (docs/sitl.md, "The embedded
        // twin"), so a ratio alone would hold the bridge to a yaw the stock vehicle never has.
        check(
            e.yaw_deg <= (0.5 * b.yaw_deg).max(YAW_FLOOR_DEG),
            format!("yaw {:.1}° against {:.1}°", e.yaw_deg, b.yaw_deg),
        );
        check(
            e.cross_track_m <= 0.5 * b.cross_track_m,
            format!(
                "cross-track {:.2} m against {:.2} m",
                e.cross_track_m, b.cross_track_m
            ),
        );
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
