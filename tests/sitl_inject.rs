//! `nfft inject` through the real nfft_inject.lua on ArduCopter SITL: refused while
//! NFFI_ENABLE is 0 (its value on a fresh vehicle), and once a ground station sets it to 1, a
//! bounded injection that the script undoes by itself. Seen in SERVO_OUTPUT_RAW, vehicle time.

mod sitl_support;

use sitl_support::bridge::nfft_command;
use sitl_support::flight::Vehicle;
use sitl_support::gcs::{Setpoint, Truth, AUTOPILOT};

const MOTOR: usize = 3;
const DURATION_S: f64 = 2.0;
const EFFECTIVENESS: &str = "0.5";

/// Vehicle-time spans where the motor's output sits at `pwm` (±1 µs), the value the script
/// said it forces. Unforced, an output moving with the controller does not stay on one value.
fn forced_spans(t: &Truth, from_ms: u64, pwm: u16) -> Vec<(u64, u64)> {
    let mut spans = Vec::new();
    let mut open: Option<u64> = None;
    let mut last = from_ms;
    for s in t.servo.iter().filter(|s| s.t_ms >= from_ms) {
        let at = s.pwm[MOTOR - 1].abs_diff(pwm) <= 1;
        match (at, open) {
            (true, None) => open = Some(s.t_ms),
            (false, Some(a)) => {
                spans.push((a, s.t_ms));
                open = None;
            }
            _ => {}
        }
        last = s.t_ms;
    }
    if let Some(a) = open {
        spans.push((a, last));
    }
    // A moving output crosses the value now and then; only a held one makes a span.
    spans.retain(|(a, b)| b - a >= 100);
    spans
}

#[test]
fn inject_is_refused_while_disabled_then_bounded_and_undone() {
    let Some(v) = Vehicle::boot("inject") else {
        return;
    };
    let gcs = &v.gcs;
    v.wait_scripts();
    assert_eq!(
        gcs.param_get("NFFI_ENABLE"),
        Some(0.0),
        "a fresh vehicle must start with failure injection off"
    );
    let hold = v.take_off();
    gcs.set_setpoint(Some(Setpoint::Hold {
        ned: hold,
        yaw: 0.0,
    }));
    gcs.fly_for(3.0);
    let connect = v.sitl.companion_connect();
    let duration = DURATION_S.to_string();
    let args = [
        "inject",
        "--connect",
        &connect,
        "--motor",
        "3",
        "--effectiveness",
        EFFECTIVENESS,
        "--duration",
        &duration,
    ];

    let before = gcs.now_ms();
    let refused = nfft_command(&args);
    let refused_err = String::from_utf8_lossy(&refused.stderr).to_string();
    gcs.fly_for(DURATION_S + 1.0);
    assert!(
        !refused.status.success(),
        "inject with NFFI_ENABLE 0 succeeded: {refused_err}"
    );
    assert!(
        refused_err.contains("NFFI_ENABLE"),
        "refusal does not say why: {refused_err}"
    );
    assert!(
        gcs.truth()
            .texts_from(AUTOPILOT, "NFFI: motor", before)
            .is_empty(),
        "the injection script acted although refused"
    );

    gcs.param_set("NFFI_ENABLE", 1.0);
    let before = gcs.now_ms();
    let ok = nfft_command(&args);
    let ok_err = String::from_utf8_lossy(&ok.stderr).to_string();
    assert!(
        ok.status.success(),
        "inject with NFFI_ENABLE 1 failed: {ok_err}"
    );
    gcs.wait_for(DURATION_S + 2.0, "\"NFFI: motor 3 released\"", |t| {
        !t.texts_from(AUTOPILOT, "NFFI: motor 3 released", before)
            .is_empty()
    });
    gcs.fly_for(2.0);
    gcs.save(&v.sitl.dir);
    let t = gcs.truth();
    let started = t.texts_from(AUTOPILOT, "NFFI: motor 3 at", before);
    let released = t.texts_from(AUTOPILOT, "NFFI: motor 3 released", before);
    // "NFFI: motor 3 at 1234 us for 2000 ms (companion)"
    let pwm: u16 = started[0]
        .text
        .split(" at ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no PWM in {:?}", started[0].text));
    let forced = forced_spans(&t, before, pwm);
    let texts_span = released[0].after_ms.saturating_sub(started[0].after_ms);
    eprintln!(
        "inject: refused ({}); enabled: {:?} → {:?}, script span {:.3} s, forced output spans {:?}",
        refused_err.trim(),
        started[0].text,
        released[0].text,
        texts_span as f64 / 1e3,
        forced
    );
    assert_eq!(
        forced.len(),
        1,
        "expected one forced span of motor {MOTOR}: {forced:?}"
    );
    let (a, b) = forced[0];
    let span_s = (b - a) as f64 / 1e3;
    assert!(
        (DURATION_S - 0.1..=DURATION_S + 0.25).contains(&span_s),
        "motor {MOTOR} forced for {span_s:.3} s, asked {DURATION_S} s"
    );
    let last = t.servo.last().unwrap().t_ms;
    assert!(b + 1000 < last, "still forced at the end of the record");
    assert!(t.armed, "disarmed during the injection");
}
