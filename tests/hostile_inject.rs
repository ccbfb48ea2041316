//! `nfft inject` run more than once against one vehicle, and asked for a motor the vehicle
//! lacks. The channel's sequence number must not restart where the previous process began (the
//! mixer script would call it stale), and SIM_ENGINE_FAIL must not "succeed" for a motor past
//! the frame.

mod inject_support;

use std::process::Command;
use std::time::Duration;

use inject_support::{inject, param_set, sim};

#[test]
fn a_second_and_third_inject_are_applied() {
    let port = 16200 + (std::process::id() % 400) as u16;
    let _sim = sim(port, "params/sitl-octa.parm");
    param_set(port, "NFFI_ENABLE", 1.0);
    for run in 1..=3 {
        let (ok, text) = inject(port, &["--duration", "1"]);
        assert!(ok, "inject number {run}: {text}");
        assert!(
            text.contains("motor 6 at 0 for 1 s"),
            "inject number {run}: {text}"
        );
        // The previous injection ends before the next is asked for (the script is busy till then).
        std::thread::sleep(Duration::from_millis(1300));
    }
}

#[test]
fn a_motor_the_vehicle_lacks_is_refused() {
    let port = 16600 + (std::process::id() % 400) as u16;
    let _sim = sim(port, "params/sitl-octa.parm");
    let out = Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args([
            "inject",
            "--connect",
            &format!("udpout:127.0.0.1:{port}"),
            "--motor",
            "9",
            "--sim",
            "--duration",
            "1",
        ])
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{text}");
    assert!(text.contains("no motor 9"), "{text}");
    assert!(text.contains("1, 2, 3, 4, 5, 6, 7, 8"), "{text}");
}
