//! Issue 15's reproduction on udpout: `nfft run` flying `nfft sim`, and a stranger on the same
//! machine sending copies of the vehicle's SERVO_OUTPUT_RAW with servo6 = 2000 from another
//! port for 4 s. The bridge drops and counts every copy and identifies nothing. The same
//! forgery put into the vehicle's own frames (the control) is identified as motor 6: the
//! copies would have been acted on had they been let in.

mod hostile_link_support;
mod ready_support;

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use hostile_link_support::{
    airborne_behind_relay, frame, parse, stop_and_count_foreign, with_servo6,
};
use mavlink::dialects::ardupilotmega::MavMessage;
use ready_support::port;

const IDENTIFIED: &str = "motor 6 Identified";

#[test]
fn servo_copies_from_another_port_are_dropped_and_counted() {
    let (_sim, relay, mut run, _gcs) = airborne_behind_relay(port(0));
    let bridge = relay.bridge().expect("the bridge sent nothing");

    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    let t0 = Instant::now();
    let mut copies = 0u64;
    while t0.elapsed() < Duration::from_secs(4) {
        if let Some(s) = relay.last_servo.lock().unwrap().take() {
            stranger
                .send_to(&frame(1, 1, &with_servo6(&s, 2000)), bridge)
                .unwrap();
            copies += 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_secs(3));
    println!(
        "{copies} forged SERVO_OUTPUT_RAW sent from {}",
        stranger.local_addr().unwrap()
    );
    assert!(copies > 100, "too few SERVO_OUTPUT_RAW to copy: {copies}");
    assert!(
        !run.said(IDENTIFIED),
        "the copies from a stranger's port were acted on:\n{}",
        run.output()
    );

    // The control: the same forgery, now in the vehicle's own datagrams.
    relay.set_tamper(Some(Box::new(|d: &[u8]| {
        let mut out = Vec::with_capacity(d.len());
        for (h, m) in parse(d) {
            let m = match &m {
                MavMessage::SERVO_OUTPUT_RAW(s) => with_servo6(s, 2000),
                _ => m,
            };
            out.extend(frame(h.system_id as u8, h.component_id, &m));
        }
        Some(out)
    })));
    let identified = run.wait_said(IDENTIFIED, Duration::from_secs(20));
    relay.set_tamper(None);
    assert!(
        identified,
        "the forged outputs were not acted on even from the vehicle's own address, so the test above proves nothing:\n{}",
        run.output()
    );

    let (out, foreign) = stop_and_count_foreign(&mut run);
    // Loopback delivers every datagram here (a few hundred per second, far below the socket's
    // buffer); the bridge may also have counted a stray datagram of its own making: none is
    // expected, so equality is asserted.
    assert_eq!(foreign, copies, "{out}");
    assert!(!out.contains("panicked"), "{out}");
}
