//! The peer vanishes for 5 s and returns: the link notices (watchdog on UDP, end of stream on
//! TCP, EIO on an unplugged serial port), reconnects with backoff and telemetry resumes.
//! The vehicle here is a minimal one built on our own framing: what is under test is the
//! link's loss and recovery, over real sockets and a real PTY.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use mavlink::dialects::ardupilotmega::*;
use nfft::link::{self, FrameDecoder, FrameEncoder, LinkConfig, LinkHandle, LinkState};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::time::{sleep, timeout, Instant};

mod pty_support;
use pty_support::open_pty;

const OUTAGE: Duration = Duration::from_secs(5);

fn vehicle_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 4,
        mavtype: MavType::MAV_TYPE_OCTOROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn imu(time_usec: u64) -> MavMessage {
    MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
        time_usec,
        zacc: -9.8,
        ..HIGHRES_IMU_DATA::DEFAULT
    })
}

/// The vehicle's traffic for one 20 ms tick: IMU always, HEARTBEAT once a second.
fn vehicle_frames(enc: &mut FrameEncoder, tick: u64, out: &mut Vec<u8>) {
    out.clear();
    if tick.is_multiple_of(50) {
        out.extend_from_slice(enc.encode(&vehicle_heartbeat()));
    }
    out.extend_from_slice(enc.encode(&imu(tick * 20_000)));
}

/// Counts the IMU frames the bridge receives, from a subscription taken before it starts.
fn count_imu(link: &LinkHandle) -> Arc<AtomicU64> {
    let n = Arc::new(AtomicU64::new(0));
    let mut rx = link.subscribe();
    let counter = n.clone();
    tokio::spawn(async move {
        loop {
            match rx.recv().await {
                Ok(f) => {
                    if matches!(f.message, MavMessage::HIGHRES_IMU(_)) {
                        counter.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                Err(_) => break,
            }
        }
    });
    n
}

async fn wait_state(link: &LinkHandle, state: LinkState, limit: Duration) -> Option<Duration> {
    let start = Instant::now();
    let mut status = link.status();
    timeout(limit, status.wait_for(|s| s.state == state))
        .await
        .ok()
        .and_then(|r| r.ok().map(|_| start.elapsed()))
}

/// The common script: connected, outage, back; returns (time to notice, time to recover).
async fn outage_and_return(
    link: &LinkHandle,
    present: &AtomicBool,
    imu_count: &AtomicU64,
    notice_limit: Duration,
    recover_limit: Duration,
) {
    assert!(
        link.wait_connected(Duration::from_secs(5)).await,
        "never connected: {:?}",
        *link.status().borrow()
    );
    sleep(Duration::from_millis(1000)).await;
    let before = imu_count.load(Ordering::Relaxed);
    assert!(before > 20, "only {before} IMU frames while connected");

    present.store(false, Ordering::SeqCst);
    let vanished = Instant::now();
    let noticed = wait_state(link, LinkState::Lost, notice_limit).await;
    assert!(
        noticed.is_some(),
        "loss not noticed within {notice_limit:?}: {:?}",
        *link.status().borrow()
    );
    println!(
        "loss noticed after {:.2} s",
        vanished.elapsed().as_secs_f64()
    );
    let reason = link
        .status()
        .borrow()
        .last_error
        .clone()
        .unwrap_or_default();
    sleep(OUTAGE.saturating_sub(vanished.elapsed())).await;

    present.store(true, Ordering::SeqCst);
    let returned = Instant::now();
    let recovered = wait_state(link, LinkState::Connected, recover_limit).await;
    assert!(
        recovered.is_some(),
        "not reconnected within {recover_limit:?} of the peer's return: {:?}",
        *link.status().borrow()
    );
    println!(
        "reconnected {:.2} s after the peer returned (lost because: {reason})",
        returned.elapsed().as_secs_f64()
    );
    let at_return = imu_count.load(Ordering::Relaxed);
    sleep(Duration::from_millis(1000)).await;
    let resumed = imu_count.load(Ordering::Relaxed) - at_return;
    assert!(
        resumed > 20,
        "telemetry did not resume: {resumed} IMU frames in 1 s"
    );
    let s = link.status().borrow().clone();
    assert_eq!(s.losses, 1, "{s:?}");
    assert!(s.opens >= 2, "{s:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udp_peer_vanishes_for_5_s_and_the_link_resumes() {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = socket.local_addr().unwrap();
    drop(socket);
    let present = Arc::new(AtomicBool::new(true));
    let flag = present.clone();
    let texts_seen = Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let texts = texts_seen.clone();
    // A vehicle that replies to whoever spoke last (SITL's UDP ports behave so), and that
    // closes its socket while absent.
    let vehicle = tokio::spawn(async move {
        let mut enc = FrameEncoder::new(1, 1);
        let mut dec = FrameDecoder::new(None);
        let mut out = Vec::new();
        let mut buf = vec![0u8; 4096];
        let mut tick = 0u64;
        loop {
            let socket = tokio::net::UdpSocket::bind(addr).await.unwrap();
            let mut peer = None;
            while flag.load(Ordering::SeqCst) {
                if let Ok(Ok((n, from))) =
                    timeout(Duration::from_millis(20), socket.recv_from(&mut buf)).await
                {
                    peer = Some(from);
                    dec.push(&buf[..n]);
                    while let Some(f) = dec.next_frame() {
                        if let MavMessage::STATUSTEXT(t) = &f.message {
                            texts
                                .lock()
                                .unwrap()
                                .push(t.text.to_str().unwrap_or("").to_string());
                        }
                    }
                    continue;
                }
                if let Some(p) = peer {
                    vehicle_frames(&mut enc, tick, &mut out);
                    let _ = socket.send_to(&out, p).await;
                }
                tick += 1;
            }
            drop(socket);
            while !flag.load(Ordering::SeqCst) {
                sleep(Duration::from_millis(20)).await;
                tick += 1;
            }
        }
    });

    let config = LinkConfig::new(format!("udpout:{addr}").parse().unwrap());
    let (link, pending) = link::prepare(config).unwrap();
    let imu_count = count_imu(&link);
    let task = pending.start();
    outage_and_return(
        &link,
        &present,
        &imu_count,
        Duration::from_secs(4),
        Duration::from_secs(4),
    )
    .await;
    let reason = link.status().borrow().clone();
    drop(link);
    task.await.unwrap();
    vehicle.abort();
    assert!(reason.vehicle_heartbeats >= 2, "{reason:?}");
    // The GCS hears that the link came back, and how long it was gone.
    let texts = texts_seen.lock().unwrap().clone();
    println!("STATUSTEXT seen by the vehicle: {texts:?}");
    assert!(
        texts.iter().any(|t| t.starts_with("nfft: link back after")),
        "{texts:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_peer_vanishes_for_5_s_and_the_link_reconnects_with_backoff() {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    drop(listener);
    let present = Arc::new(AtomicBool::new(true));
    let flag = present.clone();
    let vehicle = tokio::spawn(async move {
        let mut enc = FrameEncoder::new(1, 1);
        let mut out = Vec::new();
        let mut tick = 0u64;
        loop {
            let listener = tokio::net::TcpListener::bind(addr).await.unwrap();
            let Ok((mut stream, _)) = listener.accept().await else {
                continue;
            };
            let mut buf = vec![0u8; 4096];
            while flag.load(Ordering::SeqCst) {
                if let Ok(Ok(0)) = timeout(Duration::from_millis(20), stream.read(&mut buf)).await {
                    break;
                }
                vehicle_frames(&mut enc, tick, &mut out);
                if stream.write_all(&out).await.is_err() {
                    break;
                }
                tick += 1;
            }
            // Gone: the connection and the listening port both.
            drop(stream);
            drop(listener);
            while !flag.load(Ordering::SeqCst) {
                sleep(Duration::from_millis(20)).await;
            }
        }
    });

    let config = LinkConfig::new(format!("tcp:{addr}").parse().unwrap());
    let (link, pending) = link::prepare(config).unwrap();
    let imu_count = count_imu(&link);
    let task = pending.start();
    // End of stream is noticed at once; the backoff (0.25 s doubling to 2 s) bounds recovery.
    outage_and_return(
        &link,
        &present,
        &imu_count,
        Duration::from_secs(1),
        Duration::from_secs(5),
    )
    .await;
    drop(link);
    task.await.unwrap();
    vehicle.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serial_unplugged_for_5_s_and_replugged_resumes() {
    use std::io::{Read, Write};
    use std::os::fd::AsRawFd;
    let dir = std::env::temp_dir().join(format!("nfft-serial-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("ttyNFFT");
    let present = Arc::new(AtomicBool::new(true));
    let flag = present.clone();
    let saw_bridge = Arc::new(AtomicU64::new(0));
    let saw = saw_bridge.clone();
    let vehicle_path = path.clone();
    let first = open_pty(&vehicle_path);
    let stop = Arc::new(AtomicBool::new(false));
    let stop_vehicle = stop.clone();
    let vehicle = std::thread::spawn(move || {
        let mut enc = FrameEncoder::new(1, 1);
        let mut dec = FrameDecoder::new(None);
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        let mut tick = 0u64;
        let mut pty = Some(first);
        while !stop_vehicle.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(20));
            tick += 1;
            match (&mut pty, flag.load(Ordering::SeqCst)) {
                (Some(p), true) => {
                    // Drain what the bridge sent (non-blocking), and note its heartbeats.
                    // SAFETY: plain fcntl on an fd we own.
                    unsafe {
                        let fd = p.master.as_raw_fd();
                        let fl = libc::fcntl(fd, libc::F_GETFL);
                        libc::fcntl(fd, libc::F_SETFL, fl | libc::O_NONBLOCK);
                    }
                    while let Ok(n) = p.master.read(&mut buf) {
                        if n == 0 {
                            break;
                        }
                        dec.push(&buf[..n]);
                        while let Some(f) = dec.next_frame() {
                            if matches!(f.message, MavMessage::HEARTBEAT(_)) {
                                saw.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                    }
                    vehicle_frames(&mut enc, tick, &mut out);
                    let _ = p.master.write_all(&out);
                }
                (Some(_), false) => {
                    pty = None;
                    let _ = std::fs::remove_file(&vehicle_path);
                }
                (None, true) => pty = Some(open_pty(&vehicle_path)),
                (None, false) => {}
            }
        }
    });

    let config = LinkConfig::new(format!("serial:{}:921600", path.display()).parse().unwrap());
    let (link, pending) = link::prepare(config).unwrap();
    let imu_count = count_imu(&link);
    let task = pending.start();
    outage_and_return(
        &link,
        &present,
        &imu_count,
        Duration::from_secs(1),
        Duration::from_secs(5),
    )
    .await;
    drop(link);
    task.await.unwrap();
    stop.store(true, Ordering::SeqCst);
    vehicle.join().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        saw_bridge.load(Ordering::Relaxed) >= 2,
        "the vehicle never saw the bridge's heartbeat"
    );
}

/// With no vehicle there, what is queued is dropped and counted, never left to block the
/// sender or to reach the vehicle late.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn messages_sent_while_there_is_no_link_are_dropped_and_counted() {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    drop(listener);
    let (link, task) =
        link::spawn(LinkConfig::new(format!("tcp:{addr}").parse().unwrap())).unwrap();
    let status = link.status();
    let sent = timeout(Duration::from_secs(3), async {
        for _ in 0..500 {
            link.send(vehicle_heartbeat()).await.unwrap();
        }
    })
    .await;
    assert!(
        sent.is_ok(),
        "sending blocked on a dead link: {:?}",
        *status.borrow()
    );
    drop(link);
    task.await.unwrap();
    let s = status.borrow().clone();
    assert_eq!(s.frames_unsent, 500, "{s:?}");
    assert_eq!(s.frames_sent, 0);
    assert_eq!(s.state, LinkState::Closed);
    assert!(s.last_error.unwrap().contains("Connection refused"));
}
