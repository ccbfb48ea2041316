//! `nfft run --connect tcpin:` serves one vehicle: a second client is accepted and closed at
//! once (it reads end of stream, its bytes go nowhere), counted and said, while the first one's
//! link goes on. A tcpout link cannot be joined at all: its bytes come from the one connection
//! it made (docs/link.md).

mod hostile_link_support;
mod ready_support;

use std::io::{Read, Write};
use std::net::{TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hostile_link_support::{frame, summary_count};
use mavlink::dialects::ardupilotmega::*;
use nfft::link::FrameDecoder;
use ready_support::{port, Run, Sim};

const READY: &str = "ready: the mixer script acked the channel";

/// The vehicle as a TCP client of the bridge: `nfft sim`'s datagrams go into the stream, the
/// stream's frames come out as datagrams (one frame each, as the sim expects them).
fn vehicle_over_tcp(sim_port: u16, bridge_port: u16, stop: Arc<AtomicBool>) -> Arc<AtomicU64> {
    let tcp = connect_retrying(bridge_port);
    let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
    udp.connect(("127.0.0.1", sim_port)).unwrap();
    udp.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    tcp.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let from_bridge = Arc::new(AtomicU64::new(0));
    {
        let (mut tcp, udp, stop) = (
            tcp.try_clone().unwrap(),
            udp.try_clone().unwrap(),
            stop.clone(),
        );
        std::thread::spawn(move || {
            let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: MavType::MAV_TYPE_GCS,
                autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: MavModeFlag::empty(),
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            });
            // The sim talks to whoever sent it something.
            let _ = udp.send(&frame(255, 190, &hb));
            let mut buf = [0u8; 65536];
            while !stop.load(Ordering::Relaxed) {
                if let Ok(n) = udp.recv(&mut buf) {
                    if tcp.write_all(&buf[..n]).is_err() {
                        return;
                    }
                }
            }
        });
    }
    {
        let (mut tcp, n) = (tcp, from_bridge.clone());
        std::thread::spawn(move || {
            let mut decoder = FrameDecoder::new(None);
            let mut buf = [0u8; 4096];
            while !stop.load(Ordering::Relaxed) {
                match tcp.read(&mut buf) {
                    Ok(0) => return,
                    Ok(len) => {
                        decoder.push(&buf[..len]);
                        while let Some(f) = decoder.next_frame() {
                            n.fetch_add(1, Ordering::Relaxed);
                            let _ = udp.send(f.raw_bytes());
                        }
                    }
                    Err(_) => {}
                }
            }
        });
    }
    from_bridge
}

fn connect_retrying(port: u16) -> TcpStream {
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        match TcpStream::connect(("127.0.0.1", port)) {
            Ok(s) => return s,
            Err(e) if Instant::now() > until => panic!("cannot connect to the bridge: {e}"),
            Err(_) => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}

#[test]
fn a_second_tcp_client_is_refused_and_counted_while_the_vehicle_goes_on() {
    let sim_port = port(3);
    let bridge_port = port(2) + 1000;
    let _sim = Sim::start(sim_port);
    let mut run = Run::start(&["--connect", &format!("tcpin:127.0.0.1:{bridge_port}")]);
    let stop = Arc::new(AtomicBool::new(false));
    let from_bridge = vehicle_over_tcp(sim_port, bridge_port, stop.clone());
    assert!(
        run.wait_said(READY, Duration::from_secs(90)),
        "never ready:\n{}",
        run.output()
    );

    let forged = frame(
        1,
        1,
        &MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
            servo6_raw: 2000,
            ..SERVO_OUTPUT_RAW_DATA::DEFAULT
        }),
    );
    let attempts = 3;
    for _ in 0..attempts {
        let mut intruder = TcpStream::connect(("127.0.0.1", bridge_port)).unwrap();
        intruder
            .set_read_timeout(Some(Duration::from_secs(3)))
            .unwrap();
        // It may write before the close reaches it; nothing it writes is read.
        let _ = intruder.write_all(&forged);
        let mut buf = [0u8; 256];
        let t0 = Instant::now();
        let read = intruder.read(&mut buf);
        assert!(
            matches!(read, Ok(0))
                || read
                    .as_ref()
                    .is_err_and(|e| e.kind() == std::io::ErrorKind::ConnectionReset),
            "a second client was served: {read:?}"
        );
        assert!(
            t0.elapsed() < Duration::from_secs(2),
            "closed only after {:?}",
            t0.elapsed()
        );
    }
    let before = from_bridge.load(Ordering::Relaxed);
    std::thread::sleep(Duration::from_secs(2));
    let still = from_bridge.load(Ordering::Relaxed) - before;
    assert!(
        still > 5,
        "the vehicle's link stalled: {still} frames in 2 s"
    );
    assert!(!run.said("vehicle lost"), "{}", run.output());
    assert_eq!(
        run.count("nfft: link: refused a second connection"),
        attempts,
        "{}",
        run.output()
    );

    run.interrupt().expect("nfft run did not stop");
    stop.store(true, Ordering::Relaxed);
    let out = run.output();
    println!(
        "{}",
        out.lines()
            .rev()
            .find(|l| l.contains("nfft run: link"))
            .unwrap_or("no summary")
    );
    assert_eq!(
        summary_count(&out, "second connections refused"),
        Some(attempts as u64),
        "{out}"
    );
    assert!(!out.contains("panicked"), "{out}");
}
