//! Issue #17 on the embedded vehicle: a quad-X that loses a motor cannot be flown, and the
//! bridge's pipeline says so once the identification is confirmed (run/uncontrollable.rs), in
//! time for a parachute: every motor in hover, within 0.3 s of the failure. In ten minutes of
//! nominal aggressive flight (figure-8s in gusts) it never does. In-process, in simulated time
//! (evaluate::fly), with `[on_uncontrollable] action = "parachute"`.

use nalgebra::Vector3;
use nfft::estimate::EstimatorConfig;
use nfft::evaluate::{fly, Controller, EvalSetup, FlightSpec, Route};
use nfft::model::Vehicle;
use nfft::run::uncontrollable::UncontrollableAction;
use nfft::sim::{FailureEvent, Trajectory, WindConfig};

fn setup(vehicle: &str) -> EvalSetup {
    let vehicle = Vehicle::load(vehicle).unwrap();
    let mut est = EstimatorConfig::load(std::path::Path::new("params/estimator.toml")).unwrap();
    est.on_uncontrollable.action = UncontrollableAction::Parachute;
    EvalSetup::new(vehicle, est)
}

fn gusts(seed: u64) -> WindConfig {
    WindConfig {
        steady_ned_mps: Vector3::new(1.0 + seed as f64 * 0.5, -1.0, 0.0),
        turbulence_std_mps: 1.0,
        turbulence_tau_s: 2.0,
    }
}

#[test]
fn every_quad_motor_loss_is_called_uncontrollable_within_0_3_s() {
    for vehicle in ["params/quad-x.toml", "params/sitl-quad.toml"] {
        let setup = setup(vehicle);
        for motor in 1..=4u8 {
            let spec = FlightSpec {
                seed: u64::from(motor),
                controller: Controller::Nfft,
                route: Route::Hover,
                settle_s: 5.0,
                route_s: 4.0,
                failures: vec![FailureEvent::complete(motor, 2.0, None)],
                wind: gusts(1),
                rpm: false,
            };
            let r = fly(&setup, &spec).unwrap();
            let onset = r.at_us(2.0);
            let calls: Vec<(f64, u16)> = r
                .uncontrollable
                .iter()
                .map(|u| ((u.time_us as f64 - onset as f64) * 1e-6, u.motors))
                .collect();
            println!("{vehicle} motor {motor}: action at {calls:?}");
            assert_eq!(calls.len(), 1, "{vehicle} motor {motor}: {calls:?}");
            let (t, motors) = calls[0];
            assert_eq!(motors, 1 << (motor - 1), "{vehicle} motor {motor}");
            assert!(t > 0.0 && t <= 0.3, "{vehicle} motor {motor}: at {t:.3} s");
            assert!(r.uncontrollable[0].action == UncontrollableAction::Parachute);
        }
    }
}

#[test]
fn aggressive_nominal_quad_flight_never_calls_for_the_parachute() {
    let setup = setup("params/quad-x.toml");
    let mut flown_s = 0.0;
    // Ten minutes, as on SITL (tests/sitl_quad_nominal.rs).
    for seed in 0..10u64 {
        let spec = FlightSpec {
            seed,
            controller: Controller::Nfft,
            route: Route::Path(Trajectory::Figure8 {
                center_ned_m: Vector3::new(0.0, 0.0, -10.0),
                radius_m: 8.0,
                period_s: 8.0 + seed as f64,
                yaw_rad: 0.0,
            }),
            settle_s: 5.0,
            route_s: 60.0,
            failures: Vec::new(),
            wind: gusts(seed),
            rpm: false,
        };
        let r = fly(&setup, &spec).unwrap();
        flown_s += spec.route_s;
        assert!(
            r.uncontrollable.is_empty(),
            "seed {seed}: {:?}",
            r.uncontrollable
        );
        assert!(r.events.is_empty(), "seed {seed}: {:?}", r.events);
    }
    println!("{flown_s} s of figure-8s in gusts: no action, no identification");
}
