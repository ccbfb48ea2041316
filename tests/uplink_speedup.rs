//! The bridge's heartbeats keep the mixer script's watchdog fed on a sped-up vehicle before
//! take-off. The watchdog (NFFT_TIMEOUT, 0.4 s) runs in vehicle time; before the first
//! estimate the bridge had only the wall clock to pace by, so at `--speedup 8` its 100 ms
//! heartbeats arrived every 800 ms of vehicle time and the script said "companion link
//! silent" and "back" about ten times a wall second (SITL at --speedup 4 did the same).
//! Real binaries: `nfft sim` at 8x, `nfft run` over UDP, and a pymavlink ground station
//! (tests/py/texts.py) that records every STATUSTEXT the vehicle sends.

mod pymavlink_support;
mod ready_support;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use ready_support::{Run, Sim};

const SPEEDUP: f64 = 8.0;

#[test]
fn a_sped_up_vehicle_on_the_ground_never_hears_the_companion_link_go_silent() {
    let Some(python) = pymavlink_support::python() else {
        return;
    };
    let port = pymavlink_support::free_udp_port();
    let addr = format!("127.0.0.1:{port}");
    let _sim = Sim::with_args(port, &["--speedup", &SPEEDUP.to_string()]);
    // The ground station first, so that it hears the scripts start.
    let listen_s = 12.0;
    let mut gcs = Command::new(&python)
        .arg("-u")
        .arg(pymavlink_support::script("texts.py"))
        .arg(&addr)
        .arg(listen_s.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start texts.py");
    let mut lines = BufReader::new(gcs.stdout.take().unwrap()).lines();
    let first = lines.next().and_then(Result::ok).unwrap_or_default();
    assert!(first.starts_with("READY"), "texts.py said `{first}`");
    let connect = format!("udpout:{addr}");
    let bridge = Run::start(&["--connect", &connect, "--vehicle", "params/octocopter.toml"]);
    while !bridge.said("nfft run: ready") && bridge.started.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        bridge.said("nfft run: ready"),
        "the bridge never became ready:\n{}",
        bridge.output()
    );
    let report = lines
        .next()
        .and_then(Result::ok)
        .expect("texts.py printed no report");
    let _ = gcs.wait();
    let report: serde_json::Value = serde_json::from_str(&report).unwrap();
    let texts: Vec<&str> = report["texts"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|t| t["text"].as_str())
        .collect();
    println!("{} texts: {texts:?}", texts.len());
    assert!(
        texts.iter().any(|t| t.starts_with("NFFT: mixer ready")),
        "the ground station did not hear the mixer script start: {texts:?}"
    );
    let silent = texts
        .iter()
        .filter(|t| t.contains("companion link silent"))
        .count();
    assert_eq!(
        silent,
        0,
        "the script's watchdog tripped {silent} times in {listen_s} s of wall time ({} s of \
         vehicle time) with the bridge attached: {texts:?}",
        listen_s * SPEEDUP
    );
}
