//! nfft_inject.lua in a real Lua 5.3 VM: refuses when disabled, forces the motor's output for
//! a limited time on a channel command or an RC switch, and lets the override lapse after.

mod lua_support;
use lua_support::*;
use nfft::channel::frame::MAX_FRAME;
use nfft::channel::message::kind;
use nfft::channel::{AckStatus, Message};
use nfft::model::OutputChain;
use nfft::scripting::ScriptHost;

/// A test vehicle: NFFI_ENABLE 1 stored (a PARAM_SET before this boot), since the .parm's line
/// for it is ignored on a fresh start and the script's default is 0.
fn enabled_host(tweak: impl FnOnce(&ScriptHost)) -> ScriptHost {
    octa_host(|h| {
        h.set_param("NFFI_ENABLE", 1.0);
        tweak(h)
    })
}

/// The servo PWM ArduCopter's mixer gives a thrust fraction, by src/model/output_chain.rs,
/// truncated as ArduPilot's int16 conversion does.
fn chain_pwm(c: &OutputChain, thrust: f64) -> u16 {
    c.thrust_fraction_to_pwm(thrust).floor() as u16
}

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
    let refused = st.texts_with("NFFI: refused (companion): NFFI_ENABLE is 0");
    assert_eq!(refused.len(), 1);
    assert_eq!(refused[0].severity, 4);
}

#[test]
fn channel_command_forces_the_motor_for_its_duration_then_releases_it() {
    let mut host = enabled_host(|_| {});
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
        .texts_with("NFFI: motor 3 at 1000 us for 300 ms (companion)")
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
    let mut host = enabled_host(|h| h.set_param("NFFI_MAX_MS", 200.0));
    inject(&host, 1, 8, 0.5, 60_000);
    run(&mut host, 10, 40);
    // Half the hover thrust through ArduCopter's chain (MOT_* defaults, hover 0.35), not
    // MOT_PWM_MIN + 0.5 · 0.35 · 1000 (1175), which gives about a seventh of it.
    let want = chain_pwm(&OutputChain::default(), 0.5 * 0.35);
    assert_eq!(want, 1402);
    assert_eq!(
        host.state().active_overrides().collect::<Vec<_>>(),
        vec![(7, want)]
    );
    assert!(!host.state().texts_with("for 200 ms").is_empty());
    inject(&host, 2, 1, 0.0, 100);
    let a = run(&mut host, 50, 80);
    assert_eq!(
        a,
        vec![(2, kind::INJECT, AckStatus::Busy as u8)],
        "one injection at a time"
    );
    assert_texts_fit(&host);
}

/// pwm_for(eff) gives eff × the hover thrust through MOT_SPIN_MIN/MAX, MOT_THST_EXPO,
/// MOT_PWM_MIN/MAX and MOT_THST_HOVER as ArduPilot's output chain does, for ArduCopter's
/// defaults and for a vehicle tuned otherwise; eff 0 stops the motor (MOT_PWM_MIN, not the
/// spin-min idle).
#[test]
fn effectiveness_follows_arducopters_output_chain() {
    let tuned = OutputChain {
        pwm_min_us: 1100.0,
        pwm_max_us: 1940.0,
        spin_min: 0.12,
        spin_max: 0.9,
        thrust_expo: 0.4,
        thrust_hover: 0.3,
        ..OutputChain::default()
    };
    let linear = OutputChain {
        thrust_expo: 0.0,
        ..OutputChain::default()
    };
    for c in [OutputChain::default(), tuned, linear] {
        let mut host = enabled_host(|h| {
            h.set_param("MOT_PWM_MIN", c.pwm_min_us as f32);
            h.set_param("MOT_PWM_MAX", c.pwm_max_us as f32);
            h.set_param("MOT_SPIN_MIN", c.spin_min as f32);
            h.set_param("MOT_SPIN_MAX", c.spin_max as f32);
            h.set_param("MOT_THST_EXPO", c.thrust_expo as f32);
            h.set_param("MOT_THST_HOVER", c.thrust_hover as f32);
        });
        let mut now = 10;
        for (seq, eff) in [(1u8, 0.0f32), (2, 0.25), (3, 0.5), (4, 1.0)] {
            inject(&host, seq, 2, eff, 50);
            let a = run(&mut host, now, now + 30);
            assert_eq!(a, vec![(seq, kind::INJECT, 0)], "{c:?}");
            let got = host.state().active_overrides().collect::<Vec<_>>();
            let want = if eff == 0.0 {
                c.pwm_min_us as u16
            } else {
                chain_pwm(&c, f64::from(eff) * c.thrust_hover)
            };
            assert_eq!(got.len(), 1);
            assert_eq!(got[0].0, 1, "motor 2 is SERVO2");
            // The script computes in the VM's floats, the model in f64: one µs of rounding.
            assert!(
                got[0].1.abs_diff(want) <= 1,
                "eff {eff}: {} us, ArduPilot's chain gives {want} ({c:?})",
                got[0].1
            );
            if eff == 1.0 {
                // The motor's own hover output: what the mixer sends it when the vehicle hovers.
                let hover = chain_pwm(&c, c.thrust_hover);
                assert!(got[0].1.abs_diff(hover) <= 1);
            }
            now += 200;
            run(&mut host, now - 160, now - 10);
        }
    }
}

/// ArduPilot's motor 9–12 outputs are SERVOn_FUNCTION 82–85 (SRV_Channel.h k_motor9..12);
/// 41–44 are other functions, and motors 1–8 are 33–40.
#[test]
fn motors_9_to_12_are_found_by_functions_82_to_85() {
    for (motor, function) in [(9u8, 82.0f32), (10, 83.0), (11, 84.0), (12, 85.0)] {
        let mut host = enabled_host(|h| {
            h.set_param("SERVO12_FUNCTION", function);
            // A servo on the function number a Motor9..12 used to be confused with.
            h.set_param("SERVO13_FUNCTION", 32.0 + f32::from(motor));
            h.set_param("NFFI_RC_SCR", 1.0);
            h.set_param("NFFI_RC_MOT", f32::from(motor));
        });
        host.state_mut().aux.insert(300, 2);
        run(&mut host, 10, 50);
        assert_eq!(
            host.state().active_overrides().collect::<Vec<_>>(),
            vec![(11, 1000)],
            "motor {motor} is SERVO12 (function {function})"
        );
    }
    // Motor 8 stays function 40.
    let mut host = enabled_host(|h| {
        h.set_param("NFFI_RC_SCR", 1.0);
        h.set_param("NFFI_RC_MOT", 8.0);
    });
    host.state_mut().aux.insert(300, 2);
    run(&mut host, 10, 50);
    assert_eq!(
        host.state().active_overrides().collect::<Vec<_>>(),
        vec![(7, 1000)]
    );
}

/// NFFI_ENABLE is read at every request: a PARAM_SET to 1 after boot enables injection with no
/// reboot, and the script's default on a fresh start is 0 whatever the .parm says.
#[test]
fn enabling_by_param_set_takes_effect_without_a_reboot() {
    let mut host = octa_host(|_| {});
    assert_eq!(host.state().param("NFFI_ENABLE"), Some(0.0));
    inject(&host, 1, 3, 0.0, 200);
    assert_eq!(
        run(&mut host, 10, 60),
        vec![(1, kind::INJECT, AckStatus::Disabled as u8)]
    );
    host.set_param("NFFI_ENABLE", 1.0);
    inject(&host, 2, 3, 0.0, 200);
    assert_eq!(run(&mut host, 70, 120), vec![(2, kind::INJECT, 0)]);
    assert_eq!(
        host.state().active_overrides().collect::<Vec<_>>(),
        vec![(2, 1000)]
    );
}

/// The injection script's load and loops, counted exactly, stay far inside SCR_VM_I_COUNT.
#[test]
fn injection_stays_well_inside_the_instruction_budget() {
    let mut host = octa_host_with(true, |h| {
        h.set_param("NFFI_ENABLE", 1.0);
        h.set_param("NFFI_RC_SCR", 1.0);
    });
    inject(&host, 1, 3, 0.5, 100);
    run(&mut host, 10, 200);
    host.state_mut().aux.insert(300, 2);
    run(&mut host, 210, 300);
    host.state_mut().aux.insert(300, 0);
    run(&mut host, 310, 400);
    let st = host.instructions(INJECT).unwrap();
    eprintln!("{INJECT}: {st:?}");
    assert!(st.exact && st.callbacks > 10);
    assert!(
        st.load <= 2000 && st.callback_peak <= 2000,
        "{st:?} (SCR_VM_I_COUNT 10,000)"
    );
}

#[test]
fn bad_requests_are_refused() {
    let mut host = enabled_host(|_| {});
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
    let mut host = enabled_host(|h| {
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
            .texts_with("NFFI: refused (RC switch): NFFI_ENABLE is 0")
            .len(),
        1
    );
}

#[test]
fn disabling_mid_injection_releases_the_motor() {
    let mut host = enabled_host(|_| {});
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
