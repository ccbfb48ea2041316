//! `nfft sim` serves the vehicle it is given, refuses parameters that contradict it, and does
//! not fill up with peers that went away.

use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
    PARAM_REQUEST_READ_DATA,
};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use nfft::model::script_frame::script_frame_of;
use nfft::model::Vehicle;

struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn sim(port: u16, extra: &[&str]) -> Killed {
    let child = Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args([
            "sim",
            "--duration",
            "120",
            "--listen",
            &format!("127.0.0.1:{port}"),
        ])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(400));
    Killed(child)
}

fn send(sock: &UdpSocket, msg: &MavMessage) {
    let mut wire = Vec::new();
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    mavlink::write_versioned_msg(&mut wire, MavlinkVersion::V2, header, msg).unwrap();
    sock.send(&wire).unwrap();
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn peer(port: u16) -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    s
}

/// Whether `sock` receives any MAVLink from the sim within `wait`.
fn hears(sock: &UdpSocket, wait: Duration) -> bool {
    let t0 = Instant::now();
    let mut buf = [0u8; 4096];
    while t0.elapsed() < wait {
        if let Ok(n) = sock.recv(&mut buf) {
            if MavlinkReader::new(&buf[..n])
                .read_any_message::<MavMessage>()
                .is_ok()
            {
                return true;
            }
        }
    }
    false
}

/// The value of each named parameter the sim answers for (None: no answer within 2 s).
fn read_params(port: u16, names: &[&str]) -> Vec<Option<f32>> {
    let sock = peer(port);
    names
        .iter()
        .map(|name| {
            let t0 = Instant::now();
            let mut buf = [0u8; 4096];
            while t0.elapsed() < Duration::from_secs(2) {
                send(
                    &sock,
                    &MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                        param_index: -1,
                        target_system: 1,
                        target_component: 1,
                        param_id: (*name).into(),
                    }),
                );
                let until = Instant::now() + Duration::from_millis(200);
                while Instant::now() < until {
                    let Ok(n) = sock.recv(&mut buf) else { continue };
                    let mut r = MavlinkReader::new(&buf[..n]);
                    while let Ok((_, msg)) = r.read_any_message::<MavMessage>() {
                        if let MavMessage::PARAM_VALUE(p) = msg {
                            if p.param_id.to_str().unwrap_or_default() == *name {
                                return Some(p.param_value);
                            }
                        }
                    }
                }
            }
            None
        })
        .collect()
}

fn base_port(offset: u16) -> u16 {
    17000 + (std::process::id() % 300) as u16 * 3 + offset
}

#[test]
fn the_parameters_served_are_the_vehicles() {
    let port = base_port(0);
    let _sim = sim(port, &["--vehicle", "params/hexa-x.toml"]);
    let hexa = Vehicle::load("params/hexa-x.toml").unwrap();
    let frame = script_frame_of(&hexa).expect("a layout of the script");
    let got = read_params(
        port,
        &[
            "SERVO6_FUNCTION",
            "SERVO7_FUNCTION",
            "NFFT_FRAME",
            "MOT_PWM_MIN",
            "MOT_SPIN_MIN",
        ],
    );
    assert_eq!(got[0], Some(38.0), "{got:?}");
    // As ArduPilot serves it: the parameter exists, disabled, on a hexa with no motor 7.
    assert_eq!(got[1], Some(0.0), "a hexa has no motor 7: {got:?}");
    assert_eq!(got[2], Some(f32::from(frame.index)), "{got:?}");
    assert_eq!(
        got[3],
        Some(hexa.output_chain().pwm_min_us as f32),
        "{got:?}"
    );
    assert_eq!(got[4], Some(hexa.output_chain().spin_min as f32), "{got:?}");
}

#[test]
fn a_parm_file_of_another_frame_is_refused() {
    let out = Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args([
            "sim",
            "--vehicle",
            "params/hexa-x.toml",
            "--params",
            "params/sitl-octa.parm",
            "--duration",
            "5",
            "--listen",
            &format!("127.0.0.1:{}", base_port(1)),
        ])
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("params/sitl-octa.parm contradicts --vehicle params/hexa-x.toml")
            && err.contains("motors 1, 2, 3, 4, 5, 6, 7, 8"),
        "{err}"
    );
}

#[test]
fn silent_peers_are_dropped_and_a_refused_one_is_logged() {
    let port = base_port(2);
    // The default timeout (5 s), so the test shows what a user of `nfft sim` gets.
    let mut sim = sim(port, &[]);
    let first: Vec<UdpSocket> = (0..8).map(|_| peer(port)).collect();
    for s in &first {
        send(s, &heartbeat());
    }
    for (i, s) in first.iter().enumerate() {
        assert!(hears(s, Duration::from_secs(2)), "peer {i} not served");
    }
    let ninth = peer(port);
    send(&ninth, &heartbeat());
    assert!(
        !hears(&ninth, Duration::from_millis(500)),
        "a ninth peer was served"
    );
    // The first eight fall silent; once the timeout has passed, a newcomer takes a place.
    std::thread::sleep(Duration::from_millis(5500));
    send(&ninth, &heartbeat());
    assert!(
        hears(&ninth, Duration::from_secs(2)),
        "the ninth peer was never served"
    );
    let mut stderr = sim.0.stderr.take().unwrap();
    let _ = sim.0.kill();
    let _ = sim.0.wait();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut err).unwrap();
    assert!(err.contains("refused peer"), "{err}");
    assert!(err.contains("dropped peer"), "{err}");
}
