//! Issue #17 on real ArduCopter SITL: the hexa-X (SITL's `hexax` model, FRAME_CLASS 17 through
//! nfft_mixer.lua with NFFT_FRAME 3), every motor killed in hover and at 5 m/s, with `nfft run`
//! in one flight, against the stock vehicle (the same .parm and scripts, no bridge), which is
//! flown once per failure because it comes down. Asserted per failure, in vehicle time: the
//! motor identified without rpm within 80 ms (issue #20; it was 0.3 s), altitude within 1.5 m
//! and cross-track within 3 m, peak tilt ≤ 0.5× (issue #20; it was 0.8×) and cross-track ≤ 0.6×
//! of the stock vehicle's. Yaw may drift (a
//! hexa-X keeps yaw in one direction only); its worst rate is printed.

mod sitl_support;

use sitl_support::bridge::{no_rpm_estimator, Bridge};
use sitl_support::flight::{fly_failure_program_at, FailureRecord, Regime, Vehicle};
use sitl_support::metrics::Excursion;
use sitl_support::report::{flight_figures, ms, BridgeResponse};
use sitl_support::sitl::HEXA_X;

const FORWARD_MPS: f64 = 5.0;
const FAIL_S: f64 = 4.0;
const RECOVER_S: f64 = 5.0;
const MOTORS: u8 = 6;
/// Stock flights at once: SITL at 1x is light, and each stock flight ends in a crash.
const STOCK_AT_ONCE: usize = 3;

fn plan() -> Vec<(u8, Regime)> {
    let hover = (1..=MOTORS).map(|m| (m, Regime::Hover));
    hover
        .chain((1..=MOTORS).map(|m| (m, Regime::Forward)))
        .collect()
}

struct Flown {
    records: Vec<FailureRecord>,
    excursions: Vec<Excursion>,
    responses: Vec<BridgeResponse>,
    /// `nfft replay --json` of the bridge's own link log, when it flew.
    replay: Option<serde_json::Value>,
}

fn fly(label: &str, plan: &[(u8, Regime)], with_bridge: bool) -> Option<Flown> {
    let v = Vehicle::boot_frame(label, &HEXA_X)?;
    v.wait_scripts();
    let mut bridge = with_bridge.then(|| {
        let b = Bridge::start_for(
            &v.sitl,
            "bridge",
            &v.sitl.companion_connect(),
            HEXA_X.vehicle,
        );
        v.gcs.wait_for(20.0, "\"NFFT: bridge up\"", |t| {
            !t.texts_from(sitl_support::gcs::COMPANION, "NFFT: bridge up", 0)
                .is_empty()
        });
        b
    });
    let hold = v.take_off();
    let records = fly_failure_program_at(&v.gcs, hold, plan, FAIL_S, RECOVER_S, FORWARD_MPS);
    v.gcs.save(&v.sitl.dir);
    let (excursions, responses) =
        flight_figures(&v.gcs, bridge.as_ref(), &records, usize::from(MOTORS));
    let replay = bridge
        .as_mut()
        .map(|b| b.replay(HEXA_X.vehicle, &no_rpm_estimator(&v.sitl.dir)));
    Some(Flown {
        records,
        excursions,
        responses,
        replay,
    })
}

/// The replay's identifications confirmed between a failure's onset and its clear: (motor, ms
/// after the onset's lower bound).
fn replay_identified(replay: &Option<serde_json::Value>, f: &FailureRecord) -> Vec<(usize, u64)> {
    let events = replay
        .as_ref()
        .and_then(|r| r["events"].as_array().cloned())
        .unwrap_or_default();
    events
        .iter()
        .filter(|e| e["kind"] == "identified")
        .filter_map(|e| Some((e["motor"].as_u64()? as usize, e["confirmed_ms"].as_u64()?)))
        .filter(|&(_, t)| t >= f.onset_ms() && t <= f.clear_ms())
        .map(|(m, t)| (m, t.saturating_sub(f.onset_ms())))
        .collect()
}

/// The stock vehicle, one flight per failure, `STOCK_AT_ONCE` at a time.
fn fly_stock(plan: &[(u8, Regime)]) -> Option<Vec<Excursion>> {
    let mut out = Vec::new();
    for batch in plan.chunks(STOCK_AT_ONCE) {
        let flights: Vec<_> = batch
            .iter()
            .map(|&(motor, regime)| {
                std::thread::spawn(move || {
                    let label = format!("hexa-stock-m{motor}-{}", regime.name());
                    fly(&label, &[(motor, regime)], false)
                })
            })
            .collect();
        for f in flights {
            out.push(f.join().unwrap()?.excursions[0]);
        }
    }
    Some(out)
}

#[test]
fn every_hexa_single_failure_flown_on_sitl_against_the_stock_vehicle() {
    let plan = plan();
    let with = {
        let plan = plan.clone();
        std::thread::spawn(move || fly("hexa-nfft", &plan, true))
    };
    let stock = fly_stock(&plan);
    let with = with.join().unwrap();
    let (Some(with), Some(stock)) = (with, stock) else {
        return;
    };
    let mut problems = Vec::new();
    eprintln!(
        "| motor | regime | identified s (event) | mixer ack s | tilt ° nfft / stock | cross-track m nfft / stock | alt m nfft / stock | worst yaw rate °/s nfft / stock | yaw excursion ° nfft |"
    );
    eprintln!("|---|---|---|---|---|---|---|---|---|");
    for (i, f) in with.records.iter().enumerate() {
        let (e, b, r) = (&with.excursions[i], &stock[i], &with.responses[i]);
        eprintln!(
            "| {} | {} | {} ({}) | {} | {:.1} / {:.1} | {:.2} / {:.2} | {:.2} / {:.2} | {:.0} / {:.0} | {:.1} |",
            f.motor,
            f.regime.name(),
            ms(r.identified_ms),
            ms(r.event_ms),
            ms(r.mixer_ack_ms),
            e.tilt_deg,
            b.tilt_deg,
            e.cross_track_m,
            b.cross_track_m,
            e.altitude_m,
            b.altitude_m,
            e.worst_yaw_rate_dps,
            b.worst_yaw_rate_dps,
            e.yaw_excursion_deg,
        );
        let name = format!("motor {} {}", f.motor, f.regime.name());
        let ratio = |what: &str, n: f64, s: f64, limit: f64| {
            (
                n <= limit * s,
                format!("{what} {n:.2} against {s:.2}, limit {limit}x"),
            )
        };
        let mut checks = vec![
            // The STATUSTEXT's arrival: an upper bound on the identification.
            (
                r.identified_ms.is_some_and(|t| t <= 80),
                format!("identified after {} s, limit 0.080", ms(r.identified_ms)),
            ),
            (
                r.wrongly_blamed.is_empty(),
                format!("blamed {:?}", r.wrongly_blamed),
            ),
            (
                e.altitude_m <= 1.5,
                format!("altitude {:.2} m, limit 1.5", e.altitude_m),
            ),
            (
                e.cross_track_m <= 3.0,
                format!("cross-track {:.2} m, limit 3", e.cross_track_m),
            ),
            ratio("tilt deg", e.tilt_deg, b.tilt_deg, 0.5),
            ratio("cross-track m", e.cross_track_m, b.cross_track_m, 0.6),
        ];
        // `nfft replay` of the bridge's link log finds the same failure in the same time.
        let replayed = replay_identified(&with.replay, f);
        checks.push((
            replayed
                .iter()
                .any(|&(m, t)| m == usize::from(f.motor) && t <= 300)
                && replayed.iter().all(|&(m, _)| m == usize::from(f.motor)),
            format!("nfft replay identified {replayed:?} (motor, ms after onset)"),
        ));
        if f.regime == Regime::Forward {
            checks.push((
                e.speed_mps >= FORWARD_MPS - 1.0,
                format!("flown at {:.1} m/s", e.speed_mps),
            ));
        }
        problems.extend(
            checks
                .into_iter()
                .filter(|(ok, _)| !ok)
                .map(|(_, what)| format!("{name}: {what}")),
        );
    }
    assert!(problems.is_empty(), "{problems:#?}");
}
