//! `nfft replay` on logs that are damaged, jump in time, are not logs at all, or were flown by
//! another vehicle: it counts and reports what it skipped, carries on past every gap, and
//! refuses what it cannot replay truthfully.

use std::path::{Path, PathBuf};
use std::process::Command;

use nfft::link::tlog::Tlog;

const LOG: &str = "tests/data/sitl/hover-m1-dead.tlog";
const DAY_US: u64 = 86_400_000_000;

fn scratch(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("nfft-hostile-replay-{}-{name}", std::process::id()))
}

/// The log's records with `edit(index, time)` deciding each record's new host timestamp.
fn retimed(edit: impl Fn(usize, u64) -> u64) -> Vec<u8> {
    let log = Tlog::open(LOG).unwrap();
    let mut out = Vec::new();
    for (i, r) in log.raw_records().enumerate() {
        let mut bytes = r.to_bytes();
        bytes[..8].copy_from_slice(&edit(i, r.time_us).to_be_bytes());
        out.extend_from_slice(&bytes);
    }
    out
}

fn replay(tlog: &Path, extra: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args(["replay", "--vehicle", "params/sitl-octa.toml", "--tlog"])
        .arg(tlog)
        .args(extra)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json(tlog: &Path) -> serde_json::Value {
    let (ok, out, err) = replay(tlog, &["--json"]);
    assert!(ok, "{err}");
    serde_json::from_str(&out).unwrap()
}

fn kinds(v: &serde_json::Value) -> Vec<(u64, String)> {
    v["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["motor"].as_u64().unwrap(),
                e["kind"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

#[test]
fn a_day_long_jump_of_the_host_clock_is_reported_and_replayed_past() {
    let whole = json(Path::new(LOG));
    let n = whole["records"].as_u64().unwrap() as usize;
    let path = scratch("day-jump.tlog");
    std::fs::write(
        &path,
        retimed(|i, t| if i >= n / 2 { t + DAY_US } else { t }),
    )
    .unwrap();
    let v = json(&path);
    let _ = std::fs::remove_file(&path);
    assert_eq!(v["records"].as_u64().unwrap() as usize, n, "{v}");
    assert_eq!(kinds(&v), kinds(&whole), "{v}");
    let gaps = v["gaps"].as_array().unwrap();
    let day = gaps
        .iter()
        .find(|g| g["clock"] == "host" && g["record"].as_u64() == Some(n as u64 / 2 + 1))
        .unwrap_or_else(|| panic!("no gap at the jump: {gaps:?}"));
    let step_ms = day["to_ms"].as_u64().unwrap() - day["from_ms"].as_u64().unwrap();
    assert!(step_ms >= DAY_US / 1000, "{day}");
}

#[test]
fn a_reboot_in_the_middle_is_a_vehicle_gap_and_both_flights_are_replayed() {
    let once = std::fs::read(LOG).unwrap();
    let shifted = retimed(|_, t| t + 3_600_000_000);
    let path = scratch("reboot.tlog");
    std::fs::write(&path, [once, shifted].concat()).unwrap();
    let (ok, out, err) = replay(&path, &[]);
    let v = json(&path);
    let _ = std::fs::remove_file(&path);
    assert!(ok, "{err}");
    assert!(out.contains("the vehicle's clock steps back"), "{out}");
    let back = v["gaps"]
        .as_array()
        .unwrap()
        .iter()
        .any(|g| g["clock"] == "vehicle" && g["to_ms"].as_u64() < g["from_ms"].as_u64());
    assert!(back, "{v}");
    let identified = kinds(&v)
        .iter()
        .filter(|(m, k)| *m == 1 && k == "identified")
        .count();
    assert_eq!(identified, 2, "{v}");
}

#[test]
fn damage_is_counted_and_the_rest_replayed() {
    let mut bytes = std::fs::read(LOG).unwrap();
    let mid = bytes.len() / 3;
    for (i, b) in bytes[mid..mid + 4000].iter_mut().enumerate() {
        *b = (i as u8).wrapping_mul(37) ^ 0x5A;
    }
    let path = scratch("damaged.tlog");
    std::fs::write(&path, &bytes[..bytes.len() - 7]).unwrap();
    let v = json(&path);
    let (_, text, _) = replay(&path, &[]);
    let _ = std::fs::remove_file(&path);
    assert!(v["skipped_bytes"].as_u64().unwrap() > 0, "{v}");
    assert!(text.contains("bytes skipped between records"), "{text}");
    assert!(kinds(&v).contains(&(1, "cleared".to_string())), "{v}");
}

#[test]
fn random_bytes_are_not_a_tlog() {
    // A fixed generator: the test must not depend on luck.
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let bytes: Vec<u8> = (0..500_000)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect();
    let path = scratch("random.tlog");
    std::fs::write(&path, bytes).unwrap();
    let (ok, _, err) = replay(&path, &[]);
    let _ = std::fs::remove_file(&path);
    assert!(!ok, "{err}");
    assert!(err.contains("not a MAVLink telemetry log"), "{err}");
}

#[test]
fn a_log_of_another_frame_is_refused_unless_forced() {
    let out = Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args(["replay", "--tlog", LOG, "--vehicle", "params/quad-x.toml"])
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("FRAME_CLASS 3 has 8 motors")
            && err.contains("has 4")
            && err.contains("--force"),
        "{err}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args([
            "replay",
            "--tlog",
            LOG,
            "--vehicle",
            "params/quad-x.toml",
            "--force",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        !v["vehicle_mismatches"].as_array().unwrap().is_empty(),
        "{v}"
    );
}

/// What the logger's side sent is in a log too: `nfft run --tlog` holds the companion's own
/// HEARTBEATs (never armed), MAVProxy's the ground station's. Interleaved every half second into
/// a real SITL flight, they are counted and left out, and the replay is the clean log's: before,
/// each one read as a disarm and restarted the estimator.
#[test]
fn the_companions_and_ground_stations_own_messages_are_not_replayed() {
    use mavlink::dialects::ardupilotmega::{
        MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
    };
    let heartbeat = |system_id: u32, component_id: u8, mavtype: MavType| {
        let mut frame = Vec::new();
        let header = mavlink::MavHeader {
            system_id,
            component_id,
            sequence: 0,
        };
        let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        mavlink::write_versioned_msg(&mut frame, mavlink::MavlinkVersion::V2, header, &msg)
            .unwrap();
        frame
    };
    let log = Tlog::open(LOG).unwrap();
    let mut out = Vec::new();
    let mut next_us = None;
    let mut injected = 0u64;
    for r in log.raw_records() {
        out.extend_from_slice(&r.to_bytes());
        let due = next_us.get_or_insert(r.time_us + 500_000);
        if r.time_us >= *due {
            *due += 500_000;
            for (s, c, t) in [
                (1, 191, MavType::MAV_TYPE_ONBOARD_CONTROLLER),
                (255, 190, MavType::MAV_TYPE_GCS),
            ] {
                out.extend_from_slice(&r.time_us.to_be_bytes());
                out.extend_from_slice(&heartbeat(s, c, t));
                injected += 1;
            }
        }
    }
    let path = scratch("companion.tlog");
    std::fs::write(&path, out).unwrap();
    let clean = json(Path::new(LOG));
    let mixed = json(&path);
    let _ = std::fs::remove_file(&path);
    assert!(injected > 50, "{injected}");
    assert_eq!(mixed["other_sources"], injected);
    assert_eq!(clean["other_sources"], 0);
    assert_eq!(mixed["events"], clean["events"]);
    assert_eq!(mixed["failures"], clean["failures"]);
}
