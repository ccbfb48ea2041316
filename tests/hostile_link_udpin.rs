//! `nfft run --connect udpin:` against `nfft sim` reached as ArduPilot's `udpclient` reaches a
//! listening companion: the vehicle sends first, from a port of its own. A stranger floods the
//! bridge's port with 1000 datagrams/s (random bytes, empty datagrams, and forged vehicle
//! HEARTBEATs): the bridge keeps its peer, its traffic keeps going to the vehicle, the
//! stranger hears nothing, the watchdog never trips, and every datagram is counted. Then the
//! vehicle comes back from another port: after the link is lost the bridge follows it and says
//! so.

mod hostile_link_support;
mod ready_support;

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hostile_link_support::{frame, stop_and_count_foreign, summary_count};
use mavlink::dialects::ardupilotmega::*;
use ready_support::{port, Run, Sim};

const READY: &str = "ready: the mixer script acked the channel";
const LOST: &str = "vehicle lost";

fn heartbeat(mavtype: MavType, autopilot: MavAutopilot) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype,
        autopilot,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// The vehicle's side of a udpclient link: one socket of its own that relays `nfft sim` to the
/// bridge and the bridge back to the sim, counting what the bridge sends.
struct UdpClient {
    stop: Arc<AtomicBool>,
    from_bridge: Arc<AtomicU64>,
    /// Datagrams passed to the bridge before it first answered (it had not locked on us yet).
    unanswered: Arc<AtomicU64>,
    pub addr: SocketAddr,
}

impl UdpClient {
    fn start(sim_port: u16, bridge: SocketAddr) -> UdpClient {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let sim: SocketAddr = ([127, 0, 0, 1], sim_port).into();
        let stop = Arc::new(AtomicBool::new(false));
        let from_bridge = Arc::new(AtomicU64::new(0));
        let unanswered = Arc::new(AtomicU64::new(0));
        let addr = sock.local_addr().unwrap();
        let (s, n, u) = (stop.clone(), from_bridge.clone(), unanswered.clone());
        std::thread::spawn(move || {
            let mut buf = [0u8; 65536];
            let mut last_hb = Instant::now() - Duration::from_secs(2);
            while !s.load(Ordering::Relaxed) {
                // `nfft sim` serves whoever sends to it: a GCS-like heartbeat makes it talk
                // before the bridge can (udpin has nobody to send to until it hears us).
                if last_hb.elapsed() > Duration::from_secs(1) {
                    last_hb = Instant::now();
                    let hb = heartbeat(MavType::MAV_TYPE_GCS, MavAutopilot::MAV_AUTOPILOT_INVALID);
                    let _ = sock.send_to(&frame(255, 190, &hb), sim);
                }
                if let Ok((len, from)) = sock.recv_from(&mut buf) {
                    if from == sim {
                        let _ = sock.send_to(&buf[..len], bridge);
                        if n.load(Ordering::Relaxed) == 0 {
                            u.fetch_add(1, Ordering::Relaxed);
                        }
                    } else if from == bridge {
                        n.fetch_add(1, Ordering::Relaxed);
                        let _ = sock.send_to(&buf[..len], sim);
                    }
                }
            }
        });
        UdpClient {
            stop,
            from_bridge,
            unanswered,
            addr,
        }
    }

    fn heard_from_bridge(&self) -> u64 {
        self.from_bridge.load(Ordering::Relaxed)
    }
}

impl Drop for UdpClient {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Datagrams the bridge sends to `client` per second over `window`.
fn bridge_rate(client: &UdpClient, window: Duration) -> f64 {
    let before = client.heard_from_bridge();
    std::thread::sleep(window);
    (client.heard_from_bridge() - before) as f64 / window.as_secs_f64()
}

#[test]
fn a_flood_does_not_steal_the_peer_and_a_vehicle_on_a_new_port_is_followed_after_a_loss() {
    let sim_port = port(1);
    let bridge_port = port(2);
    let bridge: SocketAddr = ([127, 0, 0, 1], bridge_port).into();
    let _sim = Sim::start(sim_port);
    let mut run = Run::start(&["--connect", &format!("udpin:127.0.0.1:{bridge_port}")]);
    let vehicle = UdpClient::start(sim_port, bridge);
    assert!(
        run.wait_said(READY, Duration::from_secs(90)),
        "never ready:\n{}",
        run.output()
    );
    let quiet_rate = bridge_rate(&vehicle, Duration::from_secs(3));

    // 1000 datagrams/s for 6 s from a stranger: every tenth a vehicle HEARTBEAT of the right
    // system (a hijack attempt), every tenth empty, the rest random bytes.
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    stranger.set_nonblocking(true).unwrap();
    let forged_hb = frame(
        1,
        1,
        &heartbeat(
            MavType::MAV_TYPE_OCTOROTOR,
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        ),
    );
    let flood_stop = Arc::new(AtomicBool::new(false));
    let flood = {
        let (stranger, stop) = (stranger.try_clone().unwrap(), flood_stop.clone());
        std::thread::spawn(move || {
            let mut state = 0x1234_5678u32;
            let mut rand = move || {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                state
            };
            let (mut sent, mut heard, mut empties) = (0u64, 0u64, 0u64);
            let mut buf = [0u8; 4096];
            let t0 = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                let d: Vec<u8> = match sent % 10 {
                    0 => forged_hb.clone(),
                    1 => Vec::new(),
                    _ => (0..rand() % 280).map(|_| rand() as u8).collect(),
                };
                if stranger.send_to(&d, bridge).is_ok() {
                    sent += 1;
                    // An empty datagram carries nothing to frame or to count.
                    empties += u64::from(d.is_empty());
                }
                while stranger.recv_from(&mut buf).is_ok() {
                    heard += 1;
                }
                // Paced on the clock: 1000 per second on average.
                let due = t0 + Duration::from_micros(1000 * sent);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
            }
            (sent, heard, empties, t0.elapsed())
        })
    };
    std::thread::sleep(Duration::from_millis(500));
    let flood_rate = bridge_rate(&vehicle, Duration::from_secs(5));
    std::thread::sleep(Duration::from_millis(500));
    flood_stop.store(true, Ordering::Relaxed);
    let (sent, heard, empties, took) = flood.join().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    println!(
        "bridge → vehicle: {quiet_rate:.1}/s before, {flood_rate:.1}/s during a flood of {sent} datagrams in {:.1} s ({empties} empty); the stranger heard {heard}",
        took.as_secs_f64()
    );
    assert!(quiet_rate > 5.0, "the bridge hardly talks: {quiet_rate}/s");
    assert!(
        flood_rate >= 0.9 * quiet_rate,
        "bridge → vehicle fell from {quiet_rate:.1}/s to {flood_rate:.1}/s under the flood"
    );
    assert_eq!(heard, 0, "the stranger got the bridge's traffic");
    assert!(!run.said(LOST), "the watchdog tripped:\n{}", run.output());

    // The vehicle restarts on another port: the old one goes quiet, the new one talks.
    let old = vehicle.addr;
    let old_unanswered = vehicle.unanswered.load(Ordering::Relaxed);
    drop(vehicle);
    std::thread::sleep(Duration::from_millis(200));
    let moved = UdpClient::start(sim_port, bridge);
    let followed = run.wait_said(
        "nfft: link: the vehicle now talks from",
        Duration::from_secs(30),
    );
    assert!(
        followed,
        "the bridge did not follow the vehicle to {}:\n{}",
        moved.addr,
        run.output()
    );
    let line = run
        .output()
        .lines()
        .find(|l| l.contains("now talks from"))
        .unwrap()
        .to_string();
    println!("{line}");
    assert!(
        line.contains(&moved.addr.to_string()) && line.contains(&old.to_string()),
        "{line}"
    );
    assert!(
        run.said(LOST),
        "a switch of peer without a loss first:\n{}",
        run.output()
    );
    assert!(
        run.wait_said("back: pre-flight passed again", Duration::from_secs(60)),
        "not ready again after the move:\n{}",
        run.output()
    );
    assert!(bridge_rate(&moved, Duration::from_secs(2)) > 5.0);

    let (out, foreign) = stop_and_count_foreign(&mut run);
    // Every non-empty datagram of the flood is counted; so are the vehicle's own before each
    // lock: its datagrams before its first HEARTBEAT, and those from the new port while the
    // bridge still held the old one (until the watchdog declared the link lost).
    let unanswered = old_unanswered + moved.unanswered.load(Ordering::Relaxed);
    println!(
        "foreign: {foreign} counted; {} non-empty flood datagrams, {unanswered} vehicle datagrams before a lock",
        sent - empties
    );
    assert!(
        foreign >= sent - empties,
        "{foreign} counted of {} non-empty flood datagrams:\n{out}",
        sent - empties
    );
    assert!(
        foreign <= sent - empties + unanswered,
        "{foreign} counted:\n{out}"
    );
    assert_eq!(summary_count(&out, "peer changes"), Some(1), "{out}");
    assert!(!out.contains("panicked"), "{out}");
}
