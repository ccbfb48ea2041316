//! `nfft inject` against `nfft sim`: applied when the vehicle's failure-injection script is
//! enabled, refused clearly when it is not, and always bounded in time.

use std::process::{Child, Command, Stdio};

struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn sim(port: u16, parm: &str) -> Killed {
    let child = Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args([
            "sim",
            "--duration",
            "120",
            "--listen",
            &format!("127.0.0.1:{port}"),
            "--params",
            parm,
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    Killed(child)
}

fn inject(port: u16, extra: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args([
            "inject",
            "--connect",
            &format!("udpout:127.0.0.1:{port}"),
            "--motor",
            "6",
        ])
        .args(extra)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn inject_applies_when_enabled_and_refuses_when_not() {
    let base = 15000 + (std::process::id() % 500) as u16 * 2;
    let _enabled = sim(base, "params/sitl-octa.parm");
    let (ok, text) = inject(base, &["--duration", "1"]);
    assert!(ok, "{text}");
    assert!(text.contains("motor 6 at 0 for 1 s"), "{text}");
    let (ok, text) = inject(base, &["--duration", "1", "--sim"]);
    assert!(ok && text.contains("restored"), "{text}");
    let (ok, text) = inject(base, &["--duration", "100"]);
    assert!(!ok && text.contains("at most 30 s"), "{text}");

    let _disabled = sim(base + 1, "params/cube-orange-octa.parm");
    let (ok, text) = inject(base + 1, &["--duration", "1"]);
    assert!(!ok, "{text}");
    assert!(
        text.contains("refused") && text.contains("NFFI_ENABLE"),
        "{text}"
    );
}
