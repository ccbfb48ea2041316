//! Issue #19's topology on real ArduCopter SITL: SITL ← MAVProxy (PyPI) → `nfft run` on one
//! output (`udpin`) and a pymavlink ground station on another, as `sim_vehicle.py` sets it up.
//! MAVProxy does not route what the companion sends the autopilot back out to its other
//! outputs, so that ground station sees only what the autopilot itself says. With motor 3 failed
//! by SIM_ENGINE_FAIL in hover, it must see the script's failure text within 0.3 s of the
//! onset and NAMED_VALUE_FLOAT NFE3 drop, in vehicle time; and the .bin log SITL wrote must hold
//! the script's NFFT records (read back with pymavlink's DFReader).

mod pymavlink_support;
mod sitl_support;

use std::fs::File;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use pymavlink_support::{free_udp_port, python, script};
use sitl_support::bridge::Bridge;
use sitl_support::flight::{fail_motor, Vehicle};
use sitl_support::gcs::COMPANION;

const MOTOR: u8 = 3;

/// A helper process, killed with the test.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[derive(Debug)]
struct GcsText {
    text: String,
    severity: u64,
    after_ms: u64,
    before_ms: u64,
}

fn read_gcs(path: &std::path::Path) -> (Vec<GcsText>, Vec<(String, f64, u64)>) {
    let mut texts = Vec::new();
    let mut floats = Vec::new();
    for line in std::fs::read_to_string(path).unwrap_or_default().lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue; // the last line, if cut by the kill
        };
        if let Some(t) = v["text"].as_str() {
            texts.push(GcsText {
                text: t.to_string(),
                severity: v["severity"].as_u64().unwrap(),
                after_ms: v["after_ms"].as_u64().unwrap(),
                before_ms: v["before_ms"].as_u64().unwrap(),
            });
        } else if let Some(n) = v["nvf"].as_str() {
            floats.push((
                n.to_string(),
                v["value"].as_f64().unwrap(),
                v["t_ms"].as_u64().unwrap(),
            ));
        }
    }
    (texts, floats)
}

#[test]
fn a_ground_station_behind_mavproxy_sees_the_failure_announced_and_eta_drop() {
    let Some(v) = Vehicle::boot("mavproxy") else {
        return;
    };
    let py = python().expect("a Python with pymavlink");
    let has_mavproxy = Command::new(&py)
        .args(["-c", "import MAVProxy"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        has_mavproxy,
        "{} has no MAVProxy: .ci/run installs it (pip install MAVProxy)",
        py.display()
    );
    v.wait_scripts();
    let dir = v.sitl.dir.clone();
    let (bridge_port, gcs_port) = (free_udp_port(), free_udp_port());
    let log = File::create(dir.join("mavproxy.log")).unwrap();
    let _mavproxy = Proc(
        Command::new(&py)
            .current_dir(&dir)
            .args(["-m", "MAVProxy.mavproxy", "--master"])
            .arg(v.sitl.companion_connect())
            .arg("--out")
            .arg(format!("udp:127.0.0.1:{bridge_port}"))
            .arg("--out")
            .arg(format!("udp:127.0.0.1:{gcs_port}"))
            // No modules beyond the link and the outputs (the rest want matplotlib, wx and
            // friends). MAVProxy's own stream-rate requests (--streamrate 4) stay on: they
            // thin the bridge's streams on the shared link, and the bridge must ask again.
            .args(["--default-modules", "link,output"])
            .args(["--daemon", "--non-interactive", "--state-basedir"])
            .arg(&dir)
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .expect("cannot start MAVProxy"),
    );
    let seen = dir.join("mavproxy-gcs.jsonl");
    let gcs2 = Proc(
        Command::new(&py)
            .arg(script("mavproxy_gcs.py"))
            .arg(gcs_port.to_string())
            .arg(&seen)
            .stdin(Stdio::null())
            .spawn()
            .expect("cannot start the ground station"),
    );
    let mut bridge = Bridge::start_on(&v.sitl, "bridge", &format!("udpin:127.0.0.1:{bridge_port}"));
    v.gcs
        .wait_for(60.0, "\"NFFT: bridge up\" through MAVProxy", |t| {
            !t.texts_from(COMPANION, "NFFT: bridge up", 0).is_empty()
        });
    assert!(bridge.running(), "nfft run exited:\n{}", bridge.output());
    v.take_off();
    v.gcs.fly_for(3.0);
    let (onset, clear) = fail_motor(&v.gcs, MOTOR, 4.0, 4.0);
    std::thread::sleep(Duration::from_millis(500));
    drop(gcs2);
    let onset_ms = onset.after_ms;
    eprintln!(
        "[mavproxy] SIM_ENGINE_FAIL motor {MOTOR} at {onset_ms} ms (±{} ms), cleared at {} ms",
        onset.before_ms.unwrap_or(onset_ms) - onset_ms,
        clear.after_ms
    );

    let (texts, floats) = read_gcs(&seen);
    for t in texts.iter().filter(|t| t.text.starts_with("NFFT")) {
        eprintln!(
            "[mavproxy] GCS text {}..{} ms sev {}: {}",
            t.after_ms, t.before_ms, t.severity, t.text
        );
    }
    let announced = texts
        .iter()
        .find(|t| t.before_ms >= onset_ms && t.text.starts_with("NFFT: failure mixer"))
        .unwrap_or_else(|| panic!("no failure text behind MAVProxy: {texts:?}"));
    assert_eq!(announced.severity, 2, "{announced:?}");
    assert!(
        announced.text.contains(&format!("M{MOTOR} 0.00")),
        "{announced:?}"
    );
    let latency = announced.before_ms - onset_ms;
    eprintln!("[mavproxy] failure text at most {latency} ms after the onset");

    let name = format!("NFE{MOTOR}");
    let series: Vec<(u64, f64)> = floats
        .iter()
        .filter(|f| f.0 == name)
        .map(|f| (f.2, f.1))
        .collect();
    for (n, val, t) in floats
        .iter()
        .filter(|f| f.2 + 1500 >= onset_ms && f.2 <= onset_ms + 1500)
    {
        eprintln!("[mavproxy] NAMED_VALUE_FLOAT {t} ms {n} = {val}");
    }
    let before: Vec<_> = series.iter().filter(|s| s.0 < onset_ms).collect();
    assert!(before.len() >= 4, "{name} before the failure: {before:?}");
    assert!(before.iter().all(|s| s.1 == 1.0), "{before:?}");
    let dropped = series
        .iter()
        .find(|s| s.0 >= onset_ms && s.0 < clear.after_ms && s.1 == 0.0)
        .unwrap_or_else(|| panic!("{name} never 0 during the failure: {series:?}"));
    eprintln!(
        "[mavproxy] {name} 0 at {} ms, {} ms after the onset",
        dropped.0,
        dropped.0 - onset_ms
    );
    assert!(floats
        .iter()
        .any(|f| f.0 == "NFST" && f.1 == 1.0 && f.2 >= onset_ms));

    // The dataflash log SITL wrote (logging since arming).
    let logs = dir.join("logs");
    let bin = std::fs::read_dir(&logs)
        .unwrap_or_else(|e| panic!("{}: {e}", logs.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("bin")))
        .max_by_key(|p| std::fs::metadata(p).and_then(|m| m.modified()).ok())
        .expect("a .BIN log");
    let out = Command::new(&py)
        .arg(script("read_bin.py"))
        .arg(&bin)
        .arg("NFFT")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let records: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    eprintln!(
        "[mavproxy] {} NFFT records in {}",
        records.len(),
        bin.display()
    );
    for r in records.iter().take(6) {
        eprintln!("[mavproxy] NFFT {r}");
    }
    let e = format!("E{MOTOR}");
    assert!(
        records
            .iter()
            .any(|r| r["St"].as_f64() == Some(1.0) && r[e.as_str()].as_f64() == Some(0.0)),
        "no NFFT record with the failure mixer and {e} 0: {records:?}"
    );
    // When the script applied the failure mixer, in vehicle time (TimeUS is micros64 since boot).
    let applied_ms = records
        .iter()
        .find(|r| r["St"].as_f64() == Some(1.0) && r["TimeUS"].as_u64().unwrap() / 1000 >= onset_ms)
        .map(|r| r["TimeUS"].as_u64().unwrap() / 1000)
        .expect("the failure mixer in the log");
    eprintln!(
        "[mavproxy] failure mixer applied {} ms after the onset; text at most {} ms after that",
        applied_ms - onset_ms,
        announced.before_ms - applied_ms
    );
    // The script's part: the text follows the mixer within one η̂ frame behind the mixer
    // frames the uplink has queued (20 ms slots). Within issue #19's 0.3 s only because the
    // bridge asks for its streams again when they arrive slow: MAVProxy's own requests had
    // cut them to 4 Hz bursts, and the text came 0.37–0.42 s after the onset (docs/sitl.md,
    // "Behind MAVProxy").
    assert!(
        announced.before_ms - applied_ms <= 100,
        "text {} ms after the mixer",
        announced.before_ms - applied_ms
    );
    assert!(latency <= 300, "announced {latency} ms after the onset");
    bridge.kill();
}
