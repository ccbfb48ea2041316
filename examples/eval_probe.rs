use nfft::evaluate::*;
use nfft::sim::{FailureEvent, WindConfig};
fn main() {
    let setup = EvalSetup::shipped().unwrap();
    for c in Controller::ALL {
        let spec = FlightSpec {
            seed: 1,
            controller: c,
            route: Route::Rectangle {
                north_m: 90.0,
                east_m: 30.0,
                speed_mps: 7.5,
            },
            settle_s: 3.0,
            route_s: 20.0,
            failures: vec![FailureEvent::complete(6, 3.5, Some(8.5))],
            wind: WindConfig::default(),
            rpm: false,
        };
        let t = std::time::Instant::now();
        let r = fly(&setup, &spec).unwrap();
        let w = t.elapsed().as_secs_f64();
        let m = nfft::demo::metrics::flight_metrics(&r.truth, Some(r.at_us(3.5)), 5.0);
        println!(
            "{:?}: {:.1}x rt, events {:?}, applied {}, peaks {:?} pos {:.2}",
            c,
            23.0 / w,
            r.events
                .iter()
                .map(|e| (e.reported_us, e.event.motor, e.event.kind))
                .collect::<Vec<_>>(),
            r.mixers_applied.len(),
            m.peak_error_deg,
            m.mean_position_error_m
        );
    }
}
