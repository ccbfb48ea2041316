//! Issue #17 on the embedded vehicle: every single motor failure of the hexa-X (PNPNPN), in
//! hover and at 5 m/s, flown through the bridge's own pipeline (evaluate::fly: the embedded
//! ArduCopter-faithful controller and mixer, the Lua script's loop modelled, simulated time)
//! against the same flight with the stock mixer. The bridge must hold altitude within 1.5 m
//! and position within 3 m, identify the motor within 0.3 s, and cut peak tilt to 0.8× and
//! cross-track to 0.6× of the stock vehicle's. Yaw may drift; its worst rate is printed.

use nalgebra::Vector3;
use nfft::estimate::EstimatorConfig;
use nfft::evaluate::excursion::Excursion;
use nfft::evaluate::{fly, Controller, EvalSetup, FlightRecord, FlightSpec, Route};
use nfft::model::Vehicle;
use nfft::sim::{FailureEvent, WindConfig};

const FAIL_AT_S: f64 = 3.0;
const WINDOW_S: f64 = 5.0;

fn setup() -> EvalSetup {
    let vehicle = Vehicle::load("params/hexa-x.toml").unwrap();
    let est = EstimatorConfig::load(std::path::Path::new("params/estimator.toml")).unwrap();
    EvalSetup::new(vehicle, est)
}

fn flight(setup: &EvalSetup, motor: u8, speed_mps: f64, controller: Controller) -> FlightRecord {
    let spec = FlightSpec {
        seed: 17 + u64::from(motor),
        controller,
        route: if speed_mps > 0.0 {
            Route::Straight { speed_mps }
        } else {
            Route::Hover
        },
        settle_s: 5.0,
        route_s: FAIL_AT_S + WINDOW_S,
        failures: vec![FailureEvent::complete(motor, FAIL_AT_S, None)],
        wind: WindConfig {
            steady_ned_mps: Vector3::new(0.0, 1.5, 0.0),
            turbulence_std_mps: 0.3,
            turbulence_tau_s: 2.0,
        },
        rpm: false,
    };
    fly(setup, &spec).unwrap()
}

#[test]
fn every_hexa_single_failure_is_flown_better_than_the_stock_mixer() {
    let setup = setup();
    let mut failures = Vec::new();
    println!("| motor | regime | identified s | tilt ° nfft / stock | cross-track m nfft / stock | altitude m nfft / stock | position m nfft | worst yaw rate °/s nfft / stock | stock on the ground after s |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for speed in [0.0, 5.0] {
        for motor in 1..=6u8 {
            let with = flight(&setup, motor, speed, Controller::Nfft);
            let base = flight(&setup, motor, speed, Controller::Baseline);
            let onset = with.at_us(FAIL_AT_S);
            let e = Excursion::of(&with.truth, onset, WINDOW_S).unwrap();
            let b = Excursion::of(&base.truth, base.at_us(FAIL_AT_S), WINDOW_S).unwrap();
            let id_s = with
                .identified_at(motor as usize, onset, u64::MAX)
                .map(|t| (t - onset) as f64 * 1e-6);
            let regime = if speed > 0.0 { "5 m/s" } else { "hover" };
            println!(
                "| {motor} | {regime} | {} | {:.1} / {:.1} | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} | {:.0} / {:.0} | {} |",
                id_s.map_or("never".into(), |t| format!("{t:.3}")),
                e.peak_tilt_deg,
                b.peak_tilt_deg,
                e.peak_cross_track_m,
                b.peak_cross_track_m,
                e.peak_altitude_error_m,
                b.peak_altitude_error_m,
                e.peak_position_excursion_m,
                e.worst_yaw_rate_dps,
                b.worst_yaw_rate_dps,
                b.ground_contact_s.map_or("—".into(), |t| format!("{t:.2}")),
            );
            let mut fail = |what: String| failures.push(format!("motor {motor} {regime}: {what}"));
            if !id_s.is_some_and(|t| t <= 0.3) {
                fail(format!("identified at {id_s:?}, limit 0.3 s"));
            }
            if !with.false_identifications().is_empty() {
                fail(format!(
                    "false identifications {:?}",
                    with.false_identifications()
                ));
            }
            if e.ground_contact_s.is_some() || e.peak_altitude_error_m > 1.5 {
                fail(format!(
                    "altitude {:.2} m, limit 1.5",
                    e.peak_altitude_error_m
                ));
            }
            if e.peak_position_excursion_m > 3.0 {
                fail(format!(
                    "position {:.2} m, limit 3",
                    e.peak_position_excursion_m
                ));
            }
            if e.peak_tilt_deg > 0.8 * b.peak_tilt_deg {
                fail(format!(
                    "tilt {:.1}° against {:.1}°, limit 0.8x",
                    e.peak_tilt_deg, b.peak_tilt_deg
                ));
            }
            if e.peak_cross_track_m > 0.6 * b.peak_cross_track_m {
                fail(format!(
                    "cross-track {:.2} m against {:.2} m, limit 0.6x",
                    e.peak_cross_track_m, b.peak_cross_track_m
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// A double failure the allocation refuses is the other failure that cannot be flown: the
/// hexa-X loses every pair of motors in hover, with `[on_uncontrollable] action = "parachute"`.
/// Two neighbours (60° apart) leave no hover the allocation accepts, and must be called within
/// 0.3 s, naming exactly that pair; a pair 120° or 180° apart leaves a flyable vehicle, is
/// never called, and is flown (altitude within 1.5 m).
#[test]
fn hexa_double_failures_the_allocation_refuses_are_called_uncontrollable() {
    let vehicle = Vehicle::load("params/hexa-x.toml").unwrap();
    let bearing_deg: Vec<f64> = {
        let mut r = vehicle.rotors().to_vec();
        r.sort_by_key(|r| r.motor);
        r.iter()
            .map(|r| r.position_m.y.atan2(r.position_m.x).to_degrees())
            .collect()
    };
    let mut est = EstimatorConfig::load(std::path::Path::new("params/estimator.toml")).unwrap();
    est.on_uncontrollable.action = nfft::run::uncontrollable::UncontrollableAction::Parachute;
    let setup = EvalSetup::new(vehicle, est);
    let mut problems = Vec::new();
    println!("| pair | apart ° | called s | motors called | altitude m |");
    println!("|---|---|---|---|---|");
    for a in 1..=6u8 {
        for b in a + 1..=6u8 {
            let spec = FlightSpec {
                seed: u64::from(a) * 10 + u64::from(b),
                controller: Controller::Nfft,
                route: Route::Hover,
                settle_s: 5.0,
                route_s: FAIL_AT_S + 3.0,
                failures: vec![
                    FailureEvent::complete(a, FAIL_AT_S, None),
                    FailureEvent::complete(b, FAIL_AT_S, None),
                ],
                wind: WindConfig::default(),
                rpm: false,
            };
            let r = fly(&setup, &spec).unwrap();
            let onset = r.at_us(FAIL_AT_S);
            let pair = (1u16 << (a - 1)) | (1u16 << (b - 1));
            let call = r.uncontrollable.first();
            let called_s = call.map(|u| u.time_us.saturating_sub(onset) as f64 * 1e-6);
            let d = (bearing_deg[usize::from(a - 1)] - bearing_deg[usize::from(b - 1)]).abs();
            let apart = d.min(360.0 - d).round();
            let alt = Excursion::of(&r.truth, onset, 3.0)
                .unwrap()
                .peak_altitude_error_m;
            println!(
                "| {a}+{b} | {apart:.0} | {} | {:?} | {alt:.2} |",
                called_s.map_or("–".into(), |t| format!("{t:.3}")),
                call.map(|u| u.motor_numbers())
            );
            if let Some(u) = call {
                if u.motors != pair {
                    problems.push(format!("{a}+{b}: called {:?}", u.motor_numbers()));
                }
            }
            if apart < 90.0 {
                if !called_s.is_some_and(|t| t <= 0.3) {
                    problems.push(format!("{a}+{b} (neighbours): called {called_s:?}"));
                }
            } else if call.is_some() || alt > 1.5 {
                problems.push(format!(
                    "{a}+{b} ({apart:.0}° apart): called {called_s:?}, altitude {alt:.2} m"
                ));
            }
        }
    }
    assert!(problems.is_empty(), "{problems:#?}");
}
