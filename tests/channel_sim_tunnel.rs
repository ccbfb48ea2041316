//! The TUNNEL transport over a real UDP socket against `nfft sim` (the real binary, the real
//! scripts): the Rust sender's frames reach nfft_mixer.lua through the SITL-like endpoint, and
//! its acks come back as TUNNEL messages.

use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{MavMessage, HEARTBEAT_DATA};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use nfft::channel::transport::{feed_mavlink, ReplyStats};
use nfft::channel::{tunnel, uplink::quantised, Uplink, UplinkConfig};
use nfft::model::{FactorTable, MotorFactors};

struct Killed(std::process::Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn send(sock: &UdpSocket, msg: &MavMessage, seq: &mut u8) {
    let mut wire = Vec::with_capacity(300);
    // The companion's ids (the bridge's defaults): nfft_mixer.lua refuses anyone else's TUNNEL.
    let header = MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    mavlink::write_versioned_msg(&mut wire, MavlinkVersion::V2, header, msg).unwrap();
    sock.send(&wire).unwrap();
}

#[test]
fn sender_over_udp_tunnel_reaches_the_script_in_nfft_sim() {
    let port = 15100 + (std::process::id() % 300) as u16;
    let addr = format!("127.0.0.1:{port}");
    let _sim = Killed(
        Command::new(env!("CARGO_BIN_EXE_nfft"))
            .args([
                "sim",
                "--speedup",
                "1",
                "--duration",
                "60",
                "--listen",
                &addr,
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start nfft sim"),
    );
    std::thread::sleep(Duration::from_millis(300));
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(&addr).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(2)))
        .unwrap();
    let mut seq = 0u8;
    // The endpoint talks to peers that have sent it something.
    send(
        &sock,
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        &mut seq,
    );

    let rows: Vec<MotorFactors> = (0..8)
        .map(|i| {
            let a = (i as f32) * std::f32::consts::FRAC_PI_4;
            MotorFactors {
                throttle: if i == 4 { 0.0 } else { 1.0 },
                roll: -0.5 * a.sin(),
                pitch: 0.5 * a.cos(),
                yaw: if i % 2 == 0 { 0.5 } else { -0.5 },
            }
        })
        .collect();
    let table = FactorTable::new(&rows).unwrap();
    let mut up = Uplink::new(UplinkConfig::default());
    up.set_table(&table).unwrap();
    up.set_feedforward([0.0, 0.0, 0.0]).unwrap();
    let mut stats = ReplyStats::default();
    let t0 = Instant::now();
    let mut buf = [0u8; 2048];
    while t0.elapsed() < Duration::from_secs(4) {
        let now_ms = t0.elapsed().as_millis() as u64;
        if let Some(frame) = up.poll(now_ms) {
            send(&sock, &tunnel::wrap(frame, 1, 1).unwrap(), &mut seq);
        }
        if let Ok(n) = sock.recv(&mut buf) {
            let mut reader = MavlinkReader::new(&buf[..n]);
            while let Ok((_, msg)) = reader.read_any_message::<MavMessage>() {
                feed_mavlink(&mut up, now_ms, &msg, &mut stats);
            }
        }
    }
    let s = up.stats();
    eprintln!("{s:?} {stats:?}");
    assert_eq!(stats.undecodable, 0);
    // Once the table is acked only heartbeats (100 ms) and feed-forward refreshes (200 ms) go out.
    assert!(stats.replies > 30, "{stats:?}");
    assert_eq!(up.applied_table(), Some(&quantised(&table)), "{s:?}");
    assert_eq!(s.acks_rejected, 0, "{s:?}");
    assert!(up.link_up(t0.elapsed().as_millis() as u64));
    let h = s.remote_health.expect("health reports over TUNNEL");
    assert_eq!(h.mixer_state, 1);
    assert_eq!(h.watchdog_trips, 0);
}
