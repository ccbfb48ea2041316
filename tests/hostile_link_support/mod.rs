//! What the hostile-link tests share: a UDP relay between `nfft run` and `nfft sim` that knows
//! the bridge's address (so a stranger can aim at it) and can tamper with the vehicle's frames,
//! MAVLink frames built by hand, and the counters of `nfft run`'s exit summary read back.
#![allow(dead_code)]

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use mavlink::dialects::ardupilotmega::{MavMessage, SERVO_OUTPUT_RAW_DATA};
use mavlink::{MavHeader, MavlinkVersion, Message};

use crate::ready_support::{Gcs, Run, Sim};

/// What `nfft run` says once the channel is open.
pub const READY: &str = "ready: the mixer script acked the channel";

/// `nfft sim` on `vehicle_port`, a relay in front of it, `nfft run --connect udpout:` to the
/// relay, ready, and the vehicle taken off. Keep the `Sim`: dropping it stops the simulator.
pub fn airborne_behind_relay(vehicle_port: u16) -> (Sim, Relay, Run, Gcs) {
    let sim = Sim::start(vehicle_port);
    let relay = Relay::start(vehicle_port);
    let run = Run::start(&["--connect", &format!("udpout:127.0.0.1:{}", relay.port)]);
    assert!(
        run.wait_said(READY, Duration::from_secs(90)),
        "never ready:\n{}",
        run.output()
    );
    let gcs = Gcs::connect(vehicle_port);
    // In flight, where the estimator acts on what it is fed.
    gcs.take_off(&run);
    (sim, relay, run, gcs)
}

/// Stops `nfft run` and prints its link summary; returns its output and the summary's count
/// of datagrams from other sources.
pub fn stop_and_count_foreign(run: &mut Run) -> (String, u64) {
    run.interrupt().expect("nfft run did not stop");
    let out = run.output();
    let foreign = summary_count(&out, "datagrams from other sources")
        .unwrap_or_else(|| panic!("no link summary:\n{out}"));
    println!(
        "{}",
        out.lines()
            .rev()
            .find(|l| l.contains("nfft run: link"))
            .unwrap()
    );
    (out, foreign)
}

/// Encodes `msg` as MAVLink 2 from `system`/`component`.
pub fn frame(system: u8, component: u8, msg: &MavMessage) -> Vec<u8> {
    let mut wire = Vec::new();
    let header = MavHeader {
        system_id: system.into(),
        component_id: component,
        sequence: 0,
    };
    mavlink::write_versioned_msg(&mut wire, MavlinkVersion::V2, header, msg).unwrap();
    wire
}

/// The frames in one datagram with their header, parsed by the mavlink crate (not ours).
pub fn parse(datagram: &[u8]) -> Vec<(MavHeader, MavMessage)> {
    let mut reader = mavlink::MavlinkReader::new(datagram);
    let mut out = Vec::new();
    while let Ok((h, m)) = reader.read_any_message::<MavMessage>() {
        out.push((h, m));
    }
    out
}

/// SERVO_OUTPUT_RAW with servo6 pinned to `pwm_us`: the forged frame.
pub fn with_servo6(m: &SERVO_OUTPUT_RAW_DATA, pwm_us: u16) -> MavMessage {
    MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
        servo6_raw: pwm_us,
        ..m.clone()
    })
}

/// What to do with each datagram from the vehicle before it goes on to the bridge.
pub type Tamper = Box<dyn FnMut(&[u8]) -> Option<Vec<u8>> + Send>;

/// bridge (udpout) ⇄ relay ⇄ `nfft sim`, on loopback. The relay's front socket is the vehicle
/// as the bridge sees it.
pub struct Relay {
    pub port: u16,
    front: UdpSocket,
    bridge: Arc<Mutex<Option<SocketAddr>>>,
    stop: Arc<AtomicBool>,
    /// Datagrams relayed each way.
    pub to_bridge: Arc<AtomicU64>,
    pub to_vehicle: Arc<AtomicU64>,
    /// MAVLink frames in the datagrams relayed to the bridge (as the vehicle sent them).
    pub frames_to_bridge: Arc<AtomicU64>,
    /// SERVO_OUTPUT_RAW seen from the vehicle, latest first is enough.
    pub last_servo: Arc<Mutex<Option<SERVO_OUTPUT_RAW_DATA>>>,
    /// Every datagram the vehicle sent, kept when `capture` is on (seeds for the fuzzer).
    pub captured: Arc<Mutex<Vec<Vec<u8>>>>,
    pub capture: Arc<AtomicBool>,
    tamper: Arc<Mutex<Option<Tamper>>>,
    /// Vehicle → bridge datagrams are dropped (not counted as relayed) while this is on.
    pub hold: Arc<AtomicBool>,
}

impl Relay {
    pub fn start(vehicle_port: u16) -> Relay {
        let front = UdpSocket::bind("127.0.0.1:0").unwrap();
        let back = UdpSocket::bind("127.0.0.1:0").unwrap();
        back.connect(("127.0.0.1", vehicle_port)).unwrap();
        let timeout = Some(Duration::from_millis(50));
        front.set_read_timeout(timeout).unwrap();
        back.set_read_timeout(timeout).unwrap();
        let relay = Relay {
            port: front.local_addr().unwrap().port(),
            front: front.try_clone().unwrap(),
            bridge: Arc::default(),
            stop: Arc::default(),
            to_bridge: Arc::default(),
            to_vehicle: Arc::default(),
            frames_to_bridge: Arc::default(),
            last_servo: Arc::default(),
            captured: Arc::default(),
            capture: Arc::default(),
            tamper: Arc::default(),
            hold: Arc::default(),
        };
        {
            let (front, back) = (front.try_clone().unwrap(), back.try_clone().unwrap());
            let (stop, bridge, n) = (
                relay.stop.clone(),
                relay.bridge.clone(),
                relay.to_vehicle.clone(),
            );
            std::thread::spawn(move || {
                let mut buf = [0u8; 65536];
                while !stop.load(Ordering::Relaxed) {
                    if let Ok((len, from)) = front.recv_from(&mut buf) {
                        *bridge.lock().unwrap() = Some(from);
                        let _ = back.send(&buf[..len]);
                        n.fetch_add(1, Ordering::Relaxed);
                    }
                }
            });
        }
        {
            let (stop, bridge, n) = (
                relay.stop.clone(),
                relay.bridge.clone(),
                relay.to_bridge.clone(),
            );
            let frames = relay.frames_to_bridge.clone();
            let hold = relay.hold.clone();
            let (servo, captured, capture, tamper) = (
                relay.last_servo.clone(),
                relay.captured.clone(),
                relay.capture.clone(),
                relay.tamper.clone(),
            );
            std::thread::spawn(move || {
                let mut buf = [0u8; 65536];
                while !stop.load(Ordering::Relaxed) {
                    let Ok(len) = back.recv(&mut buf) else {
                        continue;
                    };
                    let d = &buf[..len];
                    if hold.load(Ordering::Relaxed) {
                        continue;
                    }
                    let parsed = parse(d);
                    for (_, m) in &parsed {
                        if let MavMessage::SERVO_OUTPUT_RAW(s) = m {
                            *servo.lock().unwrap() = Some(s.clone());
                        }
                    }
                    if capture.load(Ordering::Relaxed) {
                        captured.lock().unwrap().push(d.to_vec());
                    }
                    let out = match tamper.lock().unwrap().as_mut() {
                        Some(t) => t(d),
                        None => Some(d.to_vec()),
                    };
                    let to = *bridge.lock().unwrap();
                    if let (Some(to), Some(out)) = (to, out) {
                        let _ = front.send_to(&out, to);
                        n.fetch_add(1, Ordering::Relaxed);
                        frames.fetch_add(parsed.len() as u64, Ordering::Relaxed);
                    }
                }
            });
        }
        relay
    }

    /// The bridge's address, once it has sent anything.
    pub fn bridge(&self) -> Option<SocketAddr> {
        *self.bridge.lock().unwrap()
    }

    /// Sends `bytes` to the bridge from the vehicle's own address (a corrupt or forged frame on
    /// the vehicle's link itself, which no source check can tell apart).
    pub fn send_as_vehicle(&self, bytes: &[u8]) -> bool {
        match self.bridge() {
            Some(to) => self.front.send_to(bytes, to).is_ok(),
            None => false,
        }
    }

    pub fn set_tamper(&self, t: Option<Tamper>) {
        *self.tamper.lock().unwrap() = t;
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The number before `what` in `nfft run`'s link summary line ("link: 5 frames ok, ...").
pub fn summary_count(output: &str, what: &str) -> Option<u64> {
    let line = output
        .lines()
        .rev()
        .find(|l| l.contains("nfft run: link"))?;
    // "nfft run: link (vehicle at 127.0.0.1:5760): 5 frames ok, 0 garbage bytes, ..."
    let counts = line
        .split_once("): ")
        .or_else(|| line.split_once("link: "))?
        .1;
    counts.split(", ").find_map(|part| {
        let (n, rest) = part.split_once(' ')?;
        (rest == what).then(|| n.parse().ok()).flatten()
    })
}

/// Message id of a frame's bytes (MAVLink 2), for tallies.
pub fn message_id(msg: &MavMessage) -> u32 {
    msg.message_id()
}
