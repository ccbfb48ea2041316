//! `nfft inject` against `nfft sim`: applied when the vehicle's failure-injection script is
//! enabled, refused clearly when it is not, and always bounded in time.
//!
//! NFFI_ENABLE is a script parameter: a .parm line cannot set it on a fresh vehicle (the script
//! creates it after the defaults file is read), so the test enables it as a SITL user does,
//! with PARAM_SET once the scripts run.

mod inject_support;

use inject_support::{inject, param_set, sim};

#[test]
fn inject_applies_when_enabled_and_refuses_when_not() {
    let base = 15000 + (std::process::id() % 500) as u16 * 2;
    let _enabled = sim(base, "params/sitl-octa.parm");
    param_set(base, "NFFI_ENABLE", 1.0);
    let (ok, text) = inject(base, &["--duration", "1"]);
    assert!(ok, "{text}");
    assert!(text.contains("motor 6 at 0 for 1 s"), "{text}");
    let (ok, text) = inject(base, &["--duration", "1", "--sim"]);
    assert!(ok && text.contains("restored"), "{text}");
    let (ok, text) = inject(base, &["--duration", "100"]);
    assert!(
        !ok && text.contains("--duration") && text.contains("at most 30"),
        "{text}"
    );

    let _disabled = sim(base + 1, "params/cube-orange-octa.parm");
    let (ok, text) = inject(base + 1, &["--duration", "1"]);
    assert!(!ok, "{text}");
    assert!(
        text.contains("refused") && text.contains("NFFI_ENABLE"),
        "{text}"
    );
}
