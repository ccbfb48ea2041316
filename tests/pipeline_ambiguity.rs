//! The bridge's pipeline (run/pipeline.rs) with an ambiguous double failure, flown in process
//! by `nfft evaluate`'s loop (simulator, the Lua script's channel and loop timing modelled):
//! motors 3+6, which in steady hover leave the residual 4+5 would. The pipeline must report
//! neither pair while ambiguous, keep its mixer, excite, and then name 3 and 6 and no other.

use nfft::evaluate::controller::Controller;
use nfft::evaluate::flight::{fly, EvalSetup, FlightRecord, FlightSpec, Route};
use nfft::run::estimate_log::AllocationEvent;
use nfft::run::events::EventKind;
use nfft::sim::{FailureEvent, WindConfig};

const FAIL_AT_S: f64 = 1.0;
const RECORD_HZ: f64 = 50.0;

fn flight(pair: (u8, u8), excite: bool) -> FlightRecord {
    let mut setup = EvalSetup::shipped().expect("shipped vehicle and tuning");
    setup.estimator.excitation.enabled = excite;
    setup.record_hz = RECORD_HZ;
    let spec = FlightSpec {
        seed: 7,
        controller: Controller::Nfft,
        route: Route::Hover,
        settle_s: 6.0,
        route_s: 5.0,
        failures: vec![
            FailureEvent::complete(pair.0, FAIL_AT_S, None),
            FailureEvent::complete(pair.1, FAIL_AT_S, None),
        ],
        wind: WindConfig::default(),
        rpm: false,
    };
    fly(&setup, &spec).expect("flight")
}

fn identified(rec: &FlightRecord) -> Vec<(usize, f64)> {
    let onset = rec.at_us(FAIL_AT_S);
    rec.events
        .iter()
        .filter(|e| e.event.kind == EventKind::Identified)
        .map(|e| (e.event.motor, (e.reported_us as f64 - onset as f64) * 1e-6))
        .collect()
}

#[test]
fn an_ambiguous_pair_is_held_excited_and_then_named() {
    for pair in [(3u8, 6u8), (4, 5)] {
        let rec = flight(pair, true);
        let onset = rec.at_us(FAIL_AT_S);
        let ids = identified(&rec);
        let ambiguous_s = rec
            .bridge
            .iter()
            .filter(|r| r.time_us >= onset && r.ambiguous)
            .count() as f64
            / RECORD_HZ;
        println!(
            "motors {} + {}: identified {ids:?} (motor, s after onset); ambiguous for {ambiguous_s:.2} s of log",
            pair.0, pair.1
        );
        for e in &rec.events {
            println!(
                "  {:?} motor {} at {:.3} s, eff {:.2}",
                e.event.kind,
                e.event.motor,
                (e.reported_us as f64 - onset as f64) * 1e-6,
                e.event.effectiveness
            );
        }
        assert!(
            ambiguous_s > 0.0,
            "never ambiguous: the test proves nothing"
        );
        // Both named within 3 s, and at the end exactly they are (a wrong set the estimate
        // passes through on the way may be reported and cleared again: see docs/estimator.md).
        // 3 s, not the 1.5 s an unshaped feed-forward gave: ArduCopter's offset shaper holds
        // the turning excitation to PSC_JERK_NE (sim/fc/offsets.rs, docs/estimator.md).
        for m in [pair.0, pair.1] {
            let t = ids.iter().find(|i| i.0 == usize::from(m)).map(|i| i.1);
            assert!(t.is_some_and(|t| t <= 3.0), "motor {m}: {t:?}");
        }
        let mut failed = std::collections::BTreeSet::new();
        for e in &rec.events {
            match e.event.kind {
                EventKind::Identified => failed.insert(e.event.motor),
                EventKind::Cleared => failed.remove(&e.event.motor),
            };
        }
        assert_eq!(
            failed.into_iter().collect::<Vec<_>>(),
            vec![usize::from(pair.0), usize::from(pair.1)]
        );
        // The allocation never acted on an ambiguous estimate (every allocation is logged).
        let acted: Vec<_> = rec
            .bridge
            .iter()
            .filter(|r| r.allocation != AllocationEvent::None)
            .collect();
        assert!(!acted.is_empty());
        assert!(acted.iter().all(|r| !r.ambiguous));
    }
}

#[test]
fn without_the_excitation_the_pair_stays_unnamed() {
    let rec = flight((3, 6), false);
    let ids = identified(&rec);
    println!("motors 3 + 6, excitation off: identified {ids:?}");
    assert!(
        !ids.iter().any(|i| i.0 == 3) || !ids.iter().any(|i| i.0 == 6),
        "{ids:?}"
    );
    // Nor its twin, which in steady hover fits the data alike: the estimate says ambiguous.
    assert!(!ids.iter().any(|i| i.0 == 4 || i.0 == 5), "{ids:?}");
}
