//! `nfft sim` and `nfft inject` as the inject tests drive them: a simulator on a UDP port, a
//! PARAM_SET as a ground station sends it, and one `nfft inject` run.
#![allow(dead_code)]

use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{MavMessage, MavParamType, HEARTBEAT_DATA, PARAM_SET_DATA};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};

pub struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub fn sim(port: u16, parm: &str) -> Killed {
    let child = Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args([
            "sim",
            "--duration",
            "120",
            "--listen",
            &format!("127.0.0.1:{port}"),
            "--params",
            parm,
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    Killed(child)
}

/// PARAM_SET `name` on the vehicle at `port` until its PARAM_VALUE echoes `value`.
pub fn param_set(port: u16, name: &str, value: f32) {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(("127.0.0.1", port)).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let send = |msg: &MavMessage| {
        let mut wire = Vec::new();
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        mavlink::write_versioned_msg(&mut wire, MavlinkVersion::V2, header, msg).unwrap();
        sock.send(&wire).unwrap();
    };
    let t0 = Instant::now();
    let mut buf = [0u8; 4096];
    while t0.elapsed() < Duration::from_secs(10) {
        send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }));
        let until = Instant::now() + Duration::from_millis(300);
        while Instant::now() < until {
            let Ok(n) = sock.recv(&mut buf) else { continue };
            let mut reader = MavlinkReader::new(&buf[..n]);
            while let Ok((_, msg)) = reader.read_any_message::<MavMessage>() {
                if let MavMessage::PARAM_VALUE(p) = msg {
                    if p.param_id.to_str().unwrap_or_default() == name && p.param_value == value {
                        return;
                    }
                }
            }
        }
    }
    panic!("{name} not set to {value} on port {port}");
}

pub fn inject(port: u16, extra: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args([
            "inject",
            "--connect",
            &format!("udpout:127.0.0.1:{port}"),
            "--motor",
            "6",
        ])
        .args(extra)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
