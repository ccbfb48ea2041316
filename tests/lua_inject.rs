//! nfft_inject.lua in a real Lua 5.3 VM: refuses when disabled, forces the motor's output for
//! a limited time on a channel command or an RC switch, and lets the override lapse after.

mod lua_support;
use lua_support::*;
use nfft::channel::frame::MAX_FRAME;
use nfft::channel::message::kind;
use nfft::channel::{AckStatus, Message};
use nfft::scripting::ScriptHost;

fn inject(host: &ScriptHost, seq: u8, motor: u8, eff: f32, ms: u16) {
    let mut out = [0u8; MAX_FRAME];
    let n = Message::Inject {
        motor,
        effectiveness: eff,
        duration_ms: ms,
    }
    .encode(seq, &mut out)
    .unwrap();
    host.serial_push(0, &out[..n]).unwrap();
}

fn run(host: &mut ScriptHost, from: u64, to: u64) -> Vec<(u8, u8, u8)> {
    let mut a = Vec::new();
    for t in (from..=to).step_by(10) {
        host.tick(t);
        a.extend(acks(host));
    }
    a
}

#[test]
fn injection_refuses_clearly_when_disabled() {
    let mut host = octa_host(|h| h.set_param("NFFI_ENABLE", 0.0));
    assert!(!host
        .state()
        .texts_with("NFFI: failure injection disabled")
        .is_empty());
    inject(&host, 1, 3, 0.0, 500);
    let a = run(&mut host, 10, 100);
    assert_eq!(a, vec![(1, kind::INJECT, AckStatus::Disabled as u8)]);
    let st = host.state();
    assert_eq!(st.overrides.len(), 0, "nothing may be forced");
    let refused = st.texts_with("injection refused (companion): NFFI_ENABLE is 0");
    assert_eq!(refused.len(), 1);
    assert_eq!(refused[0].severity, 4);
}

#[test]
fn channel_command_forces_the_motor_for_its_duration_then_releases_it() {
    let mut host = octa_host(|_| {});
    inject(&host, 1, 3, 0.0, 300);
    let a = run(&mut host, 10, 60);
    assert_eq!(a, vec![(1, kind::INJECT, AckStatus::Applied as u8)]);
    // Motor 3 is SERVO3 (function 35): channel 2, held at MOT_PWM_MIN while dead.
    assert_eq!(
        host.state().active_overrides().collect::<Vec<_>>(),
        vec![(2, 1000)]
    );
    assert!(!host
        .state()
        .texts_with("NFFI: motor 3 forced to 1000 us for 300 ms (companion)")
        .is_empty());
    run(&mut host, 70, 300);
    assert_eq!(
        host.state().active_overrides().collect::<Vec<_>>(),
        vec![(2, 1000)],
        "refreshed until the end"
    );
    run(&mut host, 310, 360);
    assert!(!host
        .state()
        .texts_with("NFFI: motor 3 released (time limit)")
        .is_empty());
    // The last refresh lapses within NFFI_HOLD_MS (100 ms).
    run(&mut host, 370, 460);
    assert_eq!(host.state().active_overrides().count(), 0);
}

#[test]
fn partial_effectiveness_and_duration_cap() {
    let mut host = octa_host(|h| h.set_param("NFFI_MAX_MS", 200.0));
    inject(&host, 1, 8, 0.5, 60_000);
    run(&mut host, 10, 40);
    // 1000 + 0.5 * 0.35 * 1000 µs.
    assert_eq!(
        host.state().active_overrides().collect::<Vec<_>>(),
        vec![(7, 1175)]
    );
    assert!(!host.state().texts_with("for 200 ms").is_empty());
    inject(&host, 2, 1, 0.0, 100);
    let a = run(&mut host, 50, 80);
    assert_eq!(
        a,
        vec![(2, kind::INJECT, AckStatus::Busy as u8)],
        "one injection at a time"
    );
}

#[test]
fn bad_requests_are_refused() {
    let mut host = octa_host(|_| {});
    inject(&host, 1, 9, 0.0, 100); // an octa has no motor 9
    inject(&host, 2, 2, 1.5, 100);
    // The Rust encoder refuses NaN, so build that frame by hand.
    let mut p = vec![2u8];
    p.extend_from_slice(&f32::NAN.to_le_bytes());
    p.extend_from_slice(&100u16.to_le_bytes());
    let mut out = [0u8; MAX_FRAME];
    let n = nfft::channel::encode_frame(kind::INJECT, 3, &p, &mut out).unwrap();
    host.serial_push(0, &out[..n]).unwrap();
    let a = run(&mut host, 10, 100);
    assert_eq!(
        a,
        vec![
            (1, kind::INJECT, AckStatus::MotorCount as u8),
            (2, kind::INJECT, AckStatus::OutOfBounds as u8),
            (3, kind::INJECT, AckStatus::NotFinite as u8)
        ]
    );
    assert_eq!(host.state().overrides.len(), 0);
}

#[test]
fn rc_switch_starts_and_stops_an_injection() {
    let mut host = octa_host(|h| {
        h.set_param("NFFI_RC_SCR", 1.0);
        h.set_param("NFFI_RC_MOT", 5.0);
        h.set_param("NFFI_RC_MS", 5000.0);
    });
    host.state_mut().aux.insert(300, 0);
    run(&mut host, 10, 50);
    assert_eq!(host.state().overrides.len(), 0);
    host.state_mut().aux.insert(300, 2);
    run(&mut host, 60, 100);
    assert_eq!(
        host.state().active_overrides().collect::<Vec<_>>(),
        vec![(4, 1000)]
    );
    host.state_mut().aux.insert(300, 0);
    run(&mut host, 110, 300);
    assert!(!host
        .state()
        .texts_with("NFFI: motor 5 released (RC switch low)")
        .is_empty());
    assert_eq!(host.state().active_overrides().count(), 0);
}

#[test]
fn rc_switch_refuses_when_disabled() {
    let mut host = octa_host(|h| {
        h.set_param("NFFI_ENABLE", 0.0);
        h.set_param("NFFI_RC_SCR", 1.0);
    });
    host.state_mut().aux.insert(300, 2);
    run(&mut host, 10, 50);
    assert_eq!(host.state().overrides.len(), 0);
    assert_eq!(
        host.state()
            .texts_with("injection refused (RC switch): NFFI_ENABLE is 0")
            .len(),
        1
    );
}

#[test]
fn disabling_mid_injection_releases_the_motor() {
    let mut host = octa_host(|_| {});
    inject(&host, 1, 2, 0.0, 5000);
    run(&mut host, 10, 50);
    assert_eq!(host.state().active_overrides().count(), 1);
    host.set_param("NFFI_ENABLE", 0.0);
    run(&mut host, 60, 200);
    assert!(!host
        .state()
        .texts_with("released (NFFI_ENABLE set to 0)")
        .is_empty());
    assert_eq!(host.state().active_overrides().count(), 0);
}
