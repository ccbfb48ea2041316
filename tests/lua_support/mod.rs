//! Shared set-up for the tests that run lua/ in the ArduPilot API stand-in.
#![allow(dead_code)]

use nfft::channel::{Deframer, Message};
use nfft::scripting::ScriptHost;

pub const ROOT: &str = env!("CARGO_MANIFEST_DIR");
pub const MIXER: &str = "nfft_mixer.lua";
pub const INJECT: &str = "nfft_inject.lua";

/// ArduPilot's STATUSTEXT carries 50 characters; GCS::send_text cuts the rest.
pub const STATUSTEXT_LEN: usize = 50;

/// A flight controller as params/sitl-octa.parm configures it on a fresh start, with both
/// scripts loaded the way ArduPilot loads a scripts directory (name order: nfft_inject.lua,
/// then nfft_mixer.lua). `tweak` changes parameters before the scripts start, as values already
/// stored (a PARAM_SET before a reboot) would: the .parm's own NFFT_*/NFFI_* lines do not
/// apply, since script parameters do not exist when a defaults file is read.
pub fn octa_host(tweak: impl FnOnce(&ScriptHost)) -> ScriptHost {
    octa_host_with(false, tweak)
}

/// [`octa_host`], counting every VM instruction from the load on when `measure` is set.
pub fn octa_host_with(measure: bool, tweak: impl FnOnce(&ScriptHost)) -> ScriptHost {
    let mut host = ScriptHost::new().unwrap();
    host.set_measuring(measure);
    host.load_parm_file(format!("{ROOT}/params/sitl-octa.parm"))
        .unwrap();
    host.set_param("MOT_PWM_MIN", 1000.0);
    host.set_param("MOT_PWM_MAX", 2000.0);
    host.set_param("MOT_THST_HOVER", 0.35);
    // The serial transport alone unless a test says otherwise (the script defaults to both).
    host.set_param("NFFT_TRANSPORT", 0.0);
    host.add_serial_port(0);
    tweak(&host);
    host.load_file(format!("{ROOT}/lua/{INJECT}")).unwrap();
    host.load_file(format!("{ROOT}/lua/{MIXER}")).unwrap();
    host.tick(0);
    assert!(host.errors().is_empty(), "{:?}", host.errors());
    host
}

/// Every text the scripts sent fits one STATUSTEXT, so none reaches the GCS cut short.
pub fn assert_texts_fit(host: &ScriptHost) {
    for t in &host.state().gcs {
        if t.text.starts_with("NFFT") || t.text.starts_with("NFFI") {
            assert!(
                t.text.len() <= STATUSTEXT_LEN,
                "{} characters, ArduPilot sends {STATUSTEXT_LEN}: {:?}",
                t.text.len(),
                t.text
            );
        }
    }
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
