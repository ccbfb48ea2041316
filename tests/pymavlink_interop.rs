//! Interop with a real third-party MAVLink stack: pymavlink (from PyPI) as the peer.
//! - it sees our heartbeat and our commands (SET_MESSAGE_INTERVAL, PARAM_REQUEST_READ);
//! - we decode its telemetry at 400 messages/s without loss, over UDP, TCP and a PTY, while
//!   rejecting and counting the junk it mixes in;
//! - our .tlog reads back in pymavlink, frame for frame.

mod pymavlink_support;

use std::collections::BTreeSet;
use std::time::Duration;

use mavlink::dialects::ardupilotmega::{MavMessage, MavSeverity};
use nfft::link::{self, messages, preflight, LinkConfig, ParamTarget, VehicleRequirements};
use nfft::telemetry::{
    request_streams, spawn_telemetry, RequestTarget, SampleData, StreamMonitor, TelemetryConfig,
    TelemetryIngest, ALL_STREAMS,
};
use pymavlink_support::{free_tcp_port, free_udp_port, python, read_tlog, temp_dir, Peer};
use serde_json::Value;
use tokio::sync::broadcast::error::RecvError;

const ONBOARD_CONTROLLER: u64 = 18; // MAV_TYPE_ONBOARD_CONTROLLER
const AUTOPILOT_INVALID: u64 = 8; // MAV_AUTOPILOT_INVALID

fn saw_our_heartbeat(report: &Value) -> bool {
    report["heartbeats_from"]
        .as_array()
        .unwrap()
        .iter()
        .any(|h| {
            h[0] == 1 && h[1] == 191 && h[2] == ONBOARD_CONTROLLER && h[3] == AUTOPILOT_INVALID
        })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pymavlink_sees_our_heartbeat_commands_and_param_reads_and_our_tlog_reads_back() {
    let Some(py) = python() else { return };
    let port = free_udp_port();
    // The peer refuses HIGHRES_IMU, so the IMU stream must fall back to RAW_IMU.
    let peer = Peer::spawn(
        &py,
        &[
            "--link",
            &format!("udpin:127.0.0.1:{port}"),
            "--deny",
            "105",
        ],
    );
    let tlog_path = temp_dir("interop").join("commands.tlog");
    let mut config = LinkConfig::new(format!("udpout:127.0.0.1:{port}").parse().unwrap());
    config.tlog = Some(tlog_path.clone());
    let (link, task) = link::spawn(config).unwrap();
    let status = link.status();
    assert!(
        link.wait_connected(Duration::from_secs(10)).await,
        "no vehicle heartbeat: {:?}",
        *status.borrow()
    );

    let target = RequestTarget {
        system: 1,
        component: 1,
        ack_timeout: Duration::from_millis(500),
        tries: 3,
    };
    let grants = request_streams(&link, target, &ALL_STREAMS, 50.0)
        .await
        .unwrap();
    let granted: Vec<&str> = grants.iter().map(|g| g.message_name).collect();
    assert_eq!(
        granted,
        [
            "RAW_IMU",
            "ATTITUDE_QUATERNION",
            "LOCAL_POSITION_NED",
            "SERVO_OUTPUT_RAW",
            "ESC_TELEMETRY_1_TO_4"
        ]
    );
    assert!(grants.iter().all(|g| g.interval_us == 20_000));

    let requirements = VehicleRequirements {
        script_params: vec!["NFFT_ENABLE".into()],
        ..VehicleRequirements::conventional(8)
    };
    let names = requirements.param_names();
    let readout = link::read_params(&link, ParamTarget::default(), &names)
        .await
        .unwrap();
    assert!(readout.missing.is_empty(), "missing {:?}", readout.missing);
    let output = preflight::check(&readout, &requirements).unwrap();
    assert_eq!(output.frame_class, 17);
    assert_eq!(output.thrust_expo, 0.65);
    assert_eq!(output.motor_servos, (1..=8).collect::<Vec<u8>>());

    // The streams the peer now sends, through the telemetry task.
    let (tx, mut rx) = tokio::sync::mpsc::channel(1024);
    let (health, telemetry) = spawn_telemetry(
        &link,
        TelemetryConfig {
            request_streams: false,
            ..TelemetryConfig::default()
        },
        tx,
    );
    let mut kinds = std::collections::HashSet::new();
    let mut imu = 0;
    let until = tokio::time::Instant::now() + Duration::from_millis(1500);
    while let Ok(Some(s)) = tokio::time::timeout_at(until, rx.recv()).await {
        kinds.insert(std::mem::discriminant(&s.data));
        if let SampleData::Imu(i) = s.data {
            imu += 1;
            // RAW_IMU's milli-g and mrad/s became m/s² and rad/s.
            assert!((i.specific_force_body_mps2.z + 9.80665).abs() < 1e-9);
            assert!((i.gyro_body_radps.y + 0.020).abs() < 1e-9);
        }
    }
    // Five streams, and the vehicle's HEARTBEAT.
    assert_eq!(kinds.len(), 6, "sample kinds seen: {kinds:?}");
    assert!(imu >= 50, "only {imu} IMU samples in 1.5 s at 50 Hz");
    assert!(
        health.borrow().problems.is_empty(),
        "{:?}",
        health.borrow().problems
    );

    link.send(messages::statustext(
        MavSeverity::MAV_SEVERITY_INFO,
        "nfft test done",
    ))
    .await
    .unwrap();
    let report = peer.report(Duration::from_secs(10));
    drop(rx);
    telemetry.await.unwrap();
    drop(link);
    task.await.unwrap();

    assert!(saw_our_heartbeat(&report), "{report}");
    let requested: Vec<(u64, f64)> = report["set_message_interval"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            // [src sys, src comp, target sys, target comp, msgid, interval µs]
            assert_eq!((r[0].as_u64(), r[1].as_u64()), (Some(1), Some(191)));
            assert_eq!((r[2].as_u64(), r[3].as_u64()), (Some(1), Some(1)));
            (r[4].as_u64().unwrap(), r[5].as_f64().unwrap())
        })
        .collect();
    for id in [105, 27, 31, 32, 36, 11030] {
        assert!(
            requested.contains(&(id, 20_000.0)),
            "SET_MESSAGE_INTERVAL({id}) not seen: {requested:?}"
        );
    }
    let asked: BTreeSet<String> = report["param_requests"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r[2].as_str().unwrap().to_string())
        .collect();
    for n in &names {
        assert!(asked.contains(n), "PARAM_REQUEST_READ {n} not seen");
    }
    assert!(report["statustext"]
        .as_array()
        .unwrap()
        .iter()
        .any(|t| t == "nfft test done"));

    // Every frame we logged, and nothing else, reads back in pymavlink.
    let final_status = status.borrow().clone();
    let logged = read_tlog(&py, &tlog_path);
    assert_eq!(logged["bad"], 0, "{logged}");
    assert_eq!(
        logged["messages"].as_u64().unwrap(),
        final_status.counters.frames_ok + final_status.frames_sent,
        "pymavlink read {logged}; we received {} and sent {}",
        final_status.counters.frames_ok,
        final_status.frames_sent
    );
    assert!(logged["by_type"]["PARAM_VALUE"].as_u64().unwrap() >= names.len() as u64);
    assert!(logged["sources"]["1/191"].as_u64().unwrap() == final_status.frames_sent);
    // MAVProxy's stamp is µs since the epoch: pymavlink shows it as seconds of today.
    let now_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64();
    let first = logged["first_timestamp_s"].as_f64().unwrap();
    assert!((now_s - first).abs() < 120.0, "first tlog stamp {first}");
}

/// Sends `count` numbered telemetry messages from pymavlink at 400/s, with junk mixed in, and
/// checks each arrives exactly once and each piece of junk is counted where it belongs.
async fn decode_blast(link_for_us: String, link_for_peer: Option<String>) {
    let Some(py) = python() else { return };
    const COUNT: u64 = 1200;
    let peer_link = link_for_peer.unwrap_or_else(|| "pty".into());
    let peer = Peer::spawn(
        &py,
        &[
            "--link",
            &peer_link,
            "--blast",
            &COUNT.to_string(),
            "--rate",
            "400",
            "--junk-every",
            "50",
            "--duration",
            "30",
        ],
    );
    let address = link_for_us.replace("{pty}", &peer.info);
    let config = LinkConfig::new(address.parse().unwrap());
    let (link, pending) = link::prepare(config).unwrap();
    let mut inbound = link.subscribe();
    let status = link.status();
    let task = pending.start();

    let mut ingest = TelemetryIngest::new(StreamMonitor::new(&ALL_STREAMS, 0, u64::MAX));
    let mut seen = vec![0u32; COUNT as usize];
    let mut samples = 0u64;
    let mut lagged = 0u64;
    let mut first_us = None;
    let mut last_us = 0;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(25);
    while seen.contains(&0) {
        let frame = match tokio::time::timeout_at(deadline, inbound.recv()).await {
            Err(_) => break,
            Ok(Ok(f)) => f,
            Ok(Err(RecvError::Lagged(n))) => {
                lagged += n;
                continue;
            }
            Ok(Err(RecvError::Closed)) => break,
        };
        let k = match &frame.message {
            MavMessage::HIGHRES_IMU(m) => Some(m.time_usec / 1000),
            MavMessage::ATTITUDE_QUATERNION(m) => Some(u64::from(m.time_boot_ms)),
            MavMessage::LOCAL_POSITION_NED(m) => Some(u64::from(m.time_boot_ms)),
            MavMessage::SERVO_OUTPUT_RAW(m) => Some(u64::from(m.time_usec) / 1000),
            MavMessage::ESC_TELEMETRY_1_TO_4(m) => Some(u64::from(m.rpm[0])),
            _ => None,
        };
        if let Some(k) = k {
            seen[k as usize] += 1;
            first_us.get_or_insert(frame.host_time_us);
            last_us = frame.host_time_us;
            if ingest.step(frame.host_time_us, &frame.message).is_some() {
                samples += 1;
            }
        }
    }
    let missing: Vec<usize> = (0..seen.len()).filter(|k| seen[*k] == 0).collect();
    let doubled: Vec<usize> = (0..seen.len()).filter(|k| seen[*k] > 1).collect();

    link.send(messages::statustext(
        MavSeverity::MAV_SEVERITY_INFO,
        "nfft test done",
    ))
    .await
    .unwrap();
    let report = peer.report(Duration::from_secs(10));
    // Let the last junk after the final telemetry message be read and counted.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let counters = status.borrow().counters;
    drop(link);
    task.await.unwrap();

    assert_eq!(lagged, 0);
    assert!(
        missing.is_empty(),
        "{} of {COUNT} lost, first {:?}",
        missing.len(),
        &missing[..missing.len().min(10)]
    );
    assert!(doubled.is_empty(), "duplicated: {doubled:?}");
    assert_eq!(samples, COUNT, "every message became a sample");
    let span_s = (last_us - first_us.unwrap()) as f64 / 1e6;
    let rate = (COUNT - 1) as f64 / span_s;
    println!("{address}: {COUNT} messages in {span_s:.2} s ({rate:.0}/s), counters {counters:?}");
    assert!(rate > 300.0, "the peer sent at {rate:.0}/s, not near 400/s");

    let junk = &report["junk"];
    let n = |k: &str| junk[k].as_u64().unwrap();
    assert!(n("bad_crc_frames") >= 20, "{report}");
    assert_eq!(counters.crc_errors, n("bad_crc_frames"));
    assert_eq!(counters.unknown_messages, n("unknown_frames"));
    assert_eq!(counters.foreign_system, n("foreign_frames"));
    assert_eq!(counters.mavlink1_frames, n("mavlink1_frames"));
    // Garbage runs, plus the broken frames' bytes after their start byte.
    assert_eq!(
        counters.garbage_bytes,
        n("garbage_bytes") + n("bad_crc_frame_bytes") - n("bad_crc_frames")
    );
    assert_eq!(counters.parse_errors, 0);
    assert!(saw_our_heartbeat(&report), "{report}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn decodes_pymavlink_telemetry_at_400_per_s_over_udp() {
    let port = free_udp_port();
    decode_blast(
        format!("udpout:127.0.0.1:{port}"),
        Some(format!("udpin:127.0.0.1:{port}")),
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn decodes_pymavlink_telemetry_at_400_per_s_over_tcp() {
    let port = free_tcp_port();
    decode_blast(
        format!("tcp:127.0.0.1:{port}"),
        Some(format!("tcpin:127.0.0.1:{port}")),
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn decodes_pymavlink_telemetry_at_400_per_s_over_a_serial_pty() {
    decode_blast("serial:{pty}:921600".into(), None).await;
}

/// MAVLink 2 signing against pymavlink's: with the shared key both ends accept each other's
/// signed frames; with a different key neither does, and each side counts the rejections.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn signed_links_interoperate_with_pymavlink_and_a_wrong_key_is_refused() {
    let Some(py) = python() else { return };
    let key = link::Signing::key_from_passphrase("nfft interop");
    let hex: String = key.iter().map(|b| format!("{b:02x}")).collect();
    for right_key in [true, false] {
        let port = free_udp_port();
        let peer = Peer::spawn(
            &py,
            &[
                "--link",
                &format!("udpin:127.0.0.1:{port}"),
                "--signing-key",
                &hex,
                "--duration",
                "6",
            ],
        );
        let mut config = LinkConfig::new(format!("udpout:127.0.0.1:{port}").parse().unwrap());
        let ours = if right_key { key } else { [0x42; 32] };
        config.signing = Some(link::Signing::new(ours, 0, true, false));
        let (link, task) = link::spawn(config).unwrap();
        let status = link.status();
        let connected = link.wait_connected(Duration::from_secs(4)).await;
        if right_key {
            assert!(connected, "{:?}", *status.borrow());
            let target = RequestTarget {
                system: 1,
                component: 1,
                ack_timeout: Duration::from_millis(500),
                tries: 3,
            };
            let grants = request_streams(&link, target, &ALL_STREAMS[..1], 50.0)
                .await
                .unwrap();
            assert_eq!(grants[0].message_name, "HIGHRES_IMU");
            link.send(messages::statustext(
                MavSeverity::MAV_SEVERITY_INFO,
                "nfft test done",
            ))
            .await
            .unwrap();
        } else {
            assert!(!connected, "connected with the wrong key");
        }
        let report = peer.report(Duration::from_secs(10));
        drop(link);
        task.await.unwrap();
        // The final status, published as the task ended.
        let counters = status.borrow().counters;
        let ours_seen: Vec<&Value> = report["heartbeats_from"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|h| h[1] == 191)
            .collect();
        println!(
            "right key {right_key}: peer saw {} of our heartbeats, {} bad frames; we counted {counters:?}",
            ours_seen.len(),
            report["bad_frames_seen"]
        );
        if right_key {
            assert!(!ours_seen.is_empty() && ours_seen.iter().all(|h| h[4] == true));
            assert_eq!(report["bad_frames_seen"], 0);
            assert_eq!(counters.bad_signatures, 0);
            assert!(counters.frames_ok >= 2);
        } else {
            assert!(ours_seen.is_empty(), "{report}");
            assert!(report["bad_frames_seen"].as_u64().unwrap() >= 2, "{report}");
            assert!(counters.bad_signatures >= 2, "{counters:?}");
            assert_eq!(counters.frames_ok, 0);
        }
    }
}
