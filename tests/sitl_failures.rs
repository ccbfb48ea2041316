//! Complete motor failures on real ArduCopter SITL, in hover and at 6 m/s forward, flown
//! twice at once: with `nfft run` and without it (same .parm, same scripts). Asserted per
//! failure, in vehicle time: identified without rpm within 80 ms (issue 20; it was 0.3 s),
//! failure mixer acked within 0.4 s, altitude within 1 m, tilt ≤ 0.5× (issue 20; it was
//! 0.8×), yaw excursion ≤ 0.5× and cross-track ≤ 0.5× of the flight without the bridge; after
//! the clear, the motor healthy and the nominal mixer back in 2 s.

mod embedded_twin;
mod sitl_support;

use nfft::evaluate::controller::Controller;
use sitl_support::bridge::Bridge;
use sitl_support::flight::{fly_failure_program, FailureRecord, Regime, Vehicle, FORWARD_MPS};
use sitl_support::gcs::AUTOPILOT;
use sitl_support::metrics::Excursion;
use sitl_support::report::{flight_figures, ms, BridgeResponse};

const PLAN: [(u8, Regime); 6] = [
    (1, Regime::Hover),
    (3, Regime::Hover),
    (6, Regime::Hover),
    (1, Regime::Forward),
    (3, Regime::Forward),
    (6, Regime::Forward),
];
const FAIL_S: f64 = 4.0;
const RECOVER_S: f64 = 5.0;

struct Flown {
    records: Vec<FailureRecord>,
    /// ArduCopter's own thrust-boost trigger (Copter::thrust_loss_check: "Potential Thrust
    /// Loss (n)"): with boost on, AP_MotorsMatrix ignores its highest-output motor, which under
    /// an NFFT table is a healthy one.
    thrust_loss_texts: Vec<String>,
    excursions: Vec<Excursion>,
    responses: Vec<BridgeResponse>,
}

fn fly(label: &str, with_bridge: bool) -> Option<Flown> {
    let v = Vehicle::boot(label)?;
    v.gcs.wait_for(30.0, "the mixer script", |t| {
        !t.texts_from(AUTOPILOT, "NFFT: mixer ready", 0).is_empty()
    });
    let bridge = with_bridge.then(|| Bridge::start(&v.sitl, "bridge"));
    if bridge.is_some() {
        v.gcs.wait_for(20.0, "\"NFFT: bridge up\"", |t| {
            !t.texts_from(sitl_support::gcs::COMPANION, "NFFT: bridge up", 0)
                .is_empty()
        });
    }
    let hold = v.take_off();
    let records = fly_failure_program(&v.gcs, hold, &PLAN, FAIL_S, RECOVER_S);
    v.gcs.save(&v.sitl.dir);
    assert!(v.gcs.truth().armed, "[{label}] disarmed during the program");
    let (excursions, responses) = flight_figures(&v.gcs, bridge.as_ref(), &records, 8);
    let thrust_loss_texts = v
        .gcs
        .truth()
        .texts_from(AUTOPILOT, "Thrust Loss", 0)
        .into_iter()
        .map(|t| t.text)
        .collect();
    Some(Flown {
        records,
        thrust_loss_texts,
        excursions,
        responses,
    })
}

#[test]
fn complete_failures_in_hover_and_forward_flight_with_and_without_the_bridge() {
    let with = std::thread::spawn(|| fly("failures-bridge", true));
    let without = std::thread::spawn(|| fly("failures-baseline", false));
    let (with, without) = (with.join().unwrap(), without.join().unwrap());
    let (Some(with), Some(without)) = (with, without) else {
        return;
    };
    let mut problems = Vec::new();
    let mut twins = Vec::new();
    // (flight, what): where the twin is outside 30 % of SITL, allowed in one flight of the six.
    let mut yaw_outside: Vec<(String, String)> = Vec::new();
    let mut twin_outside: Vec<(String, String)> = Vec::new();
    for (label, flown) in [("with the bridge", &with), ("without it", &without)] {
        if !flown.thrust_loss_texts.is_empty() {
            problems.push(format!(
                "ArduCopter's thrust boost triggered {label}: {:?}",
                flown.thrust_loss_texts
            ));
        }
    }
    eprintln!(
        "| motor | regime | speed m/s nfft / base | onset ± ms | identified s (event) | mixer ack s (text) | tilt ° nfft / base | yaw excursion ° nfft / base | heading error ° nfft / base | cross-track m nfft / base | alt m nfft / base | healthy s | nominal s |"
    );
    for (i, f) in with.records.iter().enumerate() {
        let (e, b, r) = (
            &with.excursions[i],
            &without.excursions[i],
            &with.responses[i],
        );
        eprintln!(
            "| {} | {} | {:.1} / {:.1} | {} | {} ({}) | {} ({}) | {:.1} / {:.1} | {:.1} / {:.1} | {:.1} / {:.1} | {:.2} / {:.2} | {:.2} / {:.2} | {} | {} |",
            f.motor,
            f.regime.name(),
            e.speed_mps,
            b.speed_mps,
            f.onset_uncertainty_ms(),
            ms(r.identified_ms),
            ms(r.event_ms),
            ms(r.mixer_ack_ms),
            ms(r.mixer_text_ms),
            e.tilt_deg,
            b.tilt_deg,
            e.yaw_excursion_deg,
            b.yaw_excursion_deg,
            e.yaw_deg,
            b.yaw_deg,
            e.cross_track_m,
            b.cross_track_m,
            e.altitude_m,
            b.altitude_m,
            ms(r.healthy_ms),
            ms(r.nominal_ms),
        );
        let name = format!("motor {} {}", f.motor, f.regime.name());
        let mut check = |ok: bool, what: String| {
            if !ok {
                problems.push(format!("{name}: {what}"));
            }
        };
        if f.regime == Regime::Forward {
            check(
                e.speed_mps >= 5.0,
                format!("flown at {:.1} m/s", e.speed_mps),
            );
            // Like for like: both flights must meet the failure at the same speed.
            check(
                (e.speed_mps - b.speed_mps).abs() <= 1.0,
                format!(
                    "at the onset {:.1} m/s with the bridge, {:.1} m/s without (commanded {FORWARD_MPS})",
                    e.speed_mps, b.speed_mps
                ),
            );
        }
        check(
            r.identified_ms.is_some_and(|t| t <= 80),
            format!("identified after {} s", ms(r.identified_ms)),
        );
        check(
            r.wrongly_blamed.is_empty(),
            format!("also blamed {:?}", r.wrongly_blamed),
        );
        check(
            r.mixer_ack_ms.is_some_and(|t| t <= 400),
            format!("failure mixer acked after {} s", ms(r.mixer_ack_ms)),
        );
        check(
            e.altitude_m <= 1.0,
            format!("altitude off by {:.2} m", e.altitude_m),
        );
        check(
            e.tilt_deg <= 0.5 * b.tilt_deg,
            format!(
                "tilt {:.1}° against {:.1}° without the bridge",
                e.tilt_deg, b.tilt_deg
            ),
        );
        // The excursion, like the tilt, from where the vehicle pointed before the onset: the
        // heading error also holds SITL's own steady forward-flight error (0.5–1.1°, not the
        // same in two runs), which once put motor 6 at 6 m/s at 1.4° against 2.8°.
        check(
            e.yaw_excursion_deg <= 0.5 * b.yaw_excursion_deg,
            format!(
                "yaw excursion {:.1}° against {:.1}°",
                e.yaw_excursion_deg, b.yaw_excursion_deg
            ),
        );
        check(
            e.cross_track_m <= 0.5 * b.cross_track_m,
            format!(
                "cross-track {:.2} m against {:.2} m",
                e.cross_track_m, b.cross_track_m
            ),
        );
        check(
            r.healthy_ms.is_some_and(|t| t <= 2000),
            format!("reported healthy after {} s", ms(r.healthy_ms)),
        );
        check(
            r.nominal_ms.is_some_and(|t| t <= 2000),
            format!("nominal mixer back after {} s", ms(r.nominal_ms)),
        );
        // The embedded default, flown through the same failure (issue 14, point 5): within
        // 30 % of the firmware on isolation and tilt, and on yaw as below.
        let regime = match f.regime {
            Regime::Hover => embedded_twin::Regime::Hover,
            Regime::Forward => embedded_twin::Regime::Forward,
        };
        let twin = embedded_twin::fly_failure(f.motor, regime, Controller::Nfft, 1);
        twins.push((name.clone(), twin, r.identified_ms, e.tilt_deg, e.yaw_deg));
        let near = |a: f64, b: f64, floor: f64| (a - b).abs() <= (0.3 * b).max(floor);
        // Since the restart on the detection stage's alarm (issue 20) both name a dead rotor in
        // ~50 ms. SITL does not repeat itself there: its motor 3 in hover was named at 0.140 s
        // in two runs and at 0.050 s in the next (the twin: 0.057 s), and its motor 6 at 6 m/s
        // tilted 3.4° in a run where the others tilted 3.8–5.4° (the twin: 5.0°). So one flight
        // of the six may be outside on isolation and tilt, either way: it is printed, and
        // docs/sitl.md carries it. Tilt is now 3.4–5.4°, and SITL's own tilt in one flight spreads
        // 1.4–1.5° over eight runs (motor 6 at 6 m/s: 3.4–4.9°; motor 1 at 6 m/s: 3.5–4.9°),
        // with the twin at 5.0–5.2°: in one run three flights read 3.4–3.6°, so the floor is
        // 2.0°, SITL's spread and a half degree. (It was 1.5°.) Isolation is now
        // ~50 ms, where 30 % is 15 ms: the floor is 20 ms, four of SITL's 5 ms telemetry
        // periods, since its onset is itself known to ±5 ms (the table's "onset ±" column) and
        // the twin's IMU comes at 400 Hz (SITL's motor 1 at 6 m/s: 0.047 s, the twin 0.062 s).
        match (twin.isolation_s, r.identified_ms) {
            (Some(t), Some(s)) => {
                let s = s as f64 / 1000.0;
                if !near(t, s, 0.020) {
                    twin_outside.push((
                        name.clone(),
                        format!("embedded isolation {t:.3} s against SITL's {s:.3} s"),
                    ));
                }
            }
            _ => check(
                false,
                "isolation missing on the embedded vehicle or SITL".into(),
            ),
        }
        if !near(twin.tilt_deg, e.tilt_deg, 2.0) {
            twin_outside.push((
                name.clone(),
                format!(
                    "embedded tilt {:.1}° against SITL's {:.1}°",
                    twin.tilt_deg, e.tilt_deg
                ),
            ));
        }
        // Yaw as the heading error: the twin flies with none before the onset, so its heading
        // error is its excursion, and SITL's holds the steady error a user sees.
        // SITL itself does not repeat to 30 % at 1–4° (motor 3 at 6 m/s flew 3.9, 3.6,
        // 3.9, 2.3 and 3.5° in five runs of this test on this machine), so one flight of the
        // six may be outside 30 % / 1.0°, and none more than 1.5° off. (The floor was 0.5°
        // when the yaw excursions were 1–4°; with the failure named in ~50 ms they are 0.6–1.8°.)
        if !near(twin.yaw_deg, e.yaw_deg, 1.0) {
            yaw_outside.push((
                name.clone(),
                format!(
                    "embedded yaw {:.1}° against SITL's {:.1}°",
                    twin.yaw_deg, e.yaw_deg
                ),
            ));
        }
        check(
            (twin.yaw_deg - e.yaw_deg).abs() <= 1.5,
            format!(
                "embedded yaw {:.1}° against SITL's {:.1}°, more than 1.5° off",
                twin.yaw_deg, e.yaw_deg
            ),
        );
    }
    eprintln!(
        "| flight | isolation s SITL / embedded | tilt ° SITL / embedded | yaw ° SITL / embedded |"
    );
    for (name, twin, sitl_ms, tilt, yaw) in &twins {
        eprintln!(
            "| {name} | {} / {} | {tilt:.1} / {:.1} | {yaw:.1} / {:.1} |",
            ms(*sitl_ms),
            twin.isolation_s.map_or("—".into(), |t| format!("{t:.3}")),
            twin.tilt_deg,
            twin.yaw_deg
        );
    }
    allow_one_flight(&mut problems, "isolation or tilt", &twin_outside);
    allow_one_flight(&mut problems, "yaw", &yaw_outside);
    assert!(
        problems.is_empty(),
        "{} problems:\n{}",
        problems.len(),
        problems.join("\n")
    );
}

/// The twin outside SITL in at most one flight is allowed (and printed); in more, every line is
/// a problem.
fn allow_one_flight(problems: &mut Vec<String>, what: &str, outside: &[(String, String)]) {
    let flights: std::collections::BTreeSet<&str> =
        outside.iter().map(|(f, _)| f.as_str()).collect();
    for (flight, line) in outside {
        if flights.len() > 1 {
            problems.push(format!("{flight}: {line}"));
        } else {
            eprintln!("{what} outside 30 % in one flight (allowed): {flight}: {line}");
        }
    }
}
