//! MAVLink 2 signing as the defence of a link others can reach (docs/link.md), on live links
//! over real sockets: with signing on, unsigned frames (a forger without the key) are refused
//! and counted, and never reach a subscriber; an unsigned HEARTBEAT cannot choose a udpin
//! link's peer; signed frames from the vehicle pass.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::*;
use nfft::link::{self, FrameEncoder, LinkConfig, LinkHandle, LinkState, Signing};

const KEY_PHRASE: &str = "nfft hostile signing";

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_OCTOROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn servo(pwm6: u16) -> MavMessage {
    MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
        servo6_raw: pwm6,
        ..SERVO_OUTPUT_RAW_DATA::DEFAULT
    })
}

fn signed_link(address: String) -> LinkConfig {
    let mut config = LinkConfig::new(address.parse().unwrap());
    config.signing = Some(Signing::new(
        Signing::key_from_passphrase(KEY_PHRASE),
        0,
        true,
        false,
    ));
    config
}

/// The vehicle's encoders: one signing with the shared key, one without (the forger's).
fn encoders() -> (FrameEncoder, FrameEncoder) {
    let mut signed = FrameEncoder::new(1, 1);
    signed.set_signing(Some(Signing::new(
        Signing::key_from_passphrase(KEY_PHRASE),
        0,
        true,
        false,
    )));
    (signed, FrameEncoder::new(1, 1))
}

/// SERVO_OUTPUT_RAW servo6 values that reached a subscriber so far.
fn servo6_seen(rx: &mut tokio::sync::broadcast::Receiver<link::Inbound>) -> Vec<u16> {
    let mut seen = Vec::new();
    while let Ok(f) = rx.try_recv() {
        if let MavMessage::SERVO_OUTPUT_RAW(s) = f.message {
            seen.push(s.servo6_raw);
        }
    }
    seen
}

fn status(link: &LinkHandle) -> link::LinkStatus {
    link.status().borrow().clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udpout_with_signing_refuses_unsigned_frames_from_the_vehicles_own_address() {
    let vehicle = UdpSocket::bind("127.0.0.1:0").unwrap();
    vehicle
        .set_read_timeout(Some(Duration::from_secs(3)))
        .unwrap();
    let (link, task) = link::spawn(signed_link(format!(
        "udpout:{}",
        vehicle.local_addr().unwrap()
    )))
    .unwrap();
    let mut rx = link.subscribe();
    // The link speaks first (udpout): its signed HEARTBEAT tells the vehicle where it is.
    let mut buf = [0u8; 512];
    let (_, bridge) = vehicle.recv_from(&mut buf).unwrap();
    let (mut signed, mut unsigned) = encoders();

    let forged = 40;
    for _ in 0..forged / 2 {
        vehicle
            .send_to(unsigned.encode(&heartbeat()), bridge)
            .unwrap();
        vehicle
            .send_to(unsigned.encode(&servo(2000)), bridge)
            .unwrap();
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let s = status(&link);
    assert_ne!(
        s.state,
        LinkState::Connected,
        "unsigned HEARTBEATs connected the link"
    );
    assert_eq!(s.counters.unsigned_rejected, forged, "{:?}", s.counters);
    assert_eq!(s.counters.frames_ok, 0);
    assert!(servo6_seen(&mut rx).is_empty());

    // The vehicle signs: it is heard; unsigned frames in between still are not.
    for i in 0..20 {
        vehicle
            .send_to(signed.encode(&heartbeat()), bridge)
            .unwrap();
        vehicle
            .send_to(signed.encode(&servo(1500)), bridge)
            .unwrap();
        vehicle
            .send_to(unsigned.encode(&servo(2000)), bridge)
            .unwrap();
        if i == 0 {
            assert!(link.wait_connected(Duration::from_secs(2)).await);
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let s = status(&link);
    let seen = servo6_seen(&mut rx);
    println!("{:?}; servo6 seen: {} × 1500", s.counters, seen.len());
    assert_eq!(s.state, LinkState::Connected);
    assert_eq!(
        seen,
        vec![1500; 20],
        "an unsigned frame reached a subscriber"
    );
    assert_eq!(s.counters.frames_ok, 40);
    assert_eq!(s.counters.unsigned_rejected, forged + 20);
    drop(rx);
    drop(link);
    task.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udpin_with_signing_is_not_locked_by_an_unsigned_heartbeat() {
    let probe = UdpSocket::bind("127.0.0.1:0").unwrap();
    let bridge: SocketAddr = probe.local_addr().unwrap();
    drop(probe);
    let (link, task) = link::spawn(signed_link(format!("udpin:{bridge}"))).unwrap();
    let forger = UdpSocket::bind("127.0.0.1:0").unwrap();
    forger
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let vehicle = UdpSocket::bind("127.0.0.1:0").unwrap();
    vehicle
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let (mut signed, mut unsigned) = encoders();
    // Give the link time to bind.
    tokio::time::sleep(Duration::from_millis(200)).await;
    for _ in 0..20 {
        forger
            .send_to(unsigned.encode(&heartbeat()), bridge)
            .unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let s = status(&link);
    assert_eq!(s.peer, None, "an unsigned HEARTBEAT chose the peer");
    assert_eq!(s.foreign_source, 20);
    let mut buf = [0u8; 512];
    assert!(
        forger.recv_from(&mut buf).is_err(),
        "the forger was answered"
    );

    vehicle
        .send_to(signed.encode(&heartbeat()), bridge)
        .unwrap();
    assert!(link.wait_connected(Duration::from_secs(2)).await);
    assert_eq!(status(&link).peer, Some(vehicle.local_addr().unwrap()));
    // The bridge's own HEARTBEAT now goes to the vehicle, and only there.
    let t0 = Instant::now();
    let mut heard = false;
    while !heard && t0.elapsed() < Duration::from_secs(3) {
        heard = vehicle.recv_from(&mut buf).is_ok();
        vehicle
            .send_to(signed.encode(&heartbeat()), bridge)
            .unwrap();
    }
    assert!(heard, "the vehicle never heard the bridge");
    assert!(
        forger.recv_from(&mut buf).is_err(),
        "the forger was answered"
    );
    drop(link);
    task.await.unwrap();
}
