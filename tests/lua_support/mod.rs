//! Shared set-up for the tests that run lua/ in the ArduPilot API stand-in.
#![allow(dead_code)]

use nfft::channel::{Deframer, Message};
use nfft::scripting::ScriptHost;

pub const ROOT: &str = env!("CARGO_MANIFEST_DIR");
pub const MIXER: &str = "nfft_mixer.lua";
pub const INJECT: &str = "nfft_inject.lua";

/// A flight controller as params/sitl-octa.parm configures it, with both scripts loaded the
/// way ArduPilot loads a scripts directory (name order: nfft_inject.lua, then nfft_mixer.lua).
/// `tweak` changes parameters before the scripts start.
pub fn octa_host(tweak: impl FnOnce(&ScriptHost)) -> ScriptHost {
    let mut host = ScriptHost::new().unwrap();
    host.load_parm_file(format!("{ROOT}/params/sitl-octa.parm"))
        .unwrap();
    host.set_param("MOT_PWM_MIN", 1000.0);
    host.set_param("MOT_PWM_MAX", 2000.0);
    host.set_param("MOT_THST_HOVER", 0.35);
    host.set_param("NFFT_TRANSPORT", 0.0);
    host.add_serial_port(0);
    tweak(&host);
    host.load_file(format!("{ROOT}/lua/{INJECT}")).unwrap();
    host.load_file(format!("{ROOT}/lua/{MIXER}")).unwrap();
    host.tick(0);
    assert!(host.errors().is_empty(), "{:?}", host.errors());
    host
}

/// Decodes everything the scripts wrote to serial port 0.
pub fn replies(host: &ScriptHost) -> Vec<Message> {
    let bytes = host.serial_take(0).unwrap();
    let mut d = Deframer::default();
    let mut out = Vec::new();
    d.push(&bytes, |f| {
        out.push(
            nfft::channel::decode_raw(&f)
                .expect("script sent a frame Rust cannot decode")
                .1,
        )
    });
    assert_eq!(d.stats().bad_crc, 0);
    out
}

pub fn acks(host: &ScriptHost) -> Vec<(u8, u8, u8)> {
    replies(host)
        .into_iter()
        .filter_map(|m| match m {
            Message::Ack { seq, kind, status } => Some((seq, kind, status)),
            _ => None,
        })
        .collect()
}

pub fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}
