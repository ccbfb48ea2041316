//! Issue 15 on real ArduCopter SITL: nfft_mixer.lua takes TUNNEL frames only from its
//! companion. A ground station on SERIAL0 sends valid failure tables in TUNNEL; the script
//! refuses and counts them (its STATUSTEXT), answers none and applies none, while the bridge's
//! own frames on SERIAL1 are still acked. Before that, ArduPilot's routing is checked on the
//! companion's port: a TUNNEL for system 1 reaches the script, one for system 42 does not.
//! Every wait is in vehicle time.

mod sitl_support;

use std::io::Write;
use std::net::{Shutdown, TcpStream};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkReader};
use nfft::channel::frame::MAX_FRAME;
use nfft::channel::message::kind;
use nfft::channel::{decode, tunnel, Message, MixerUpdate};
use nfft::model::{FactorTable, MotorFactors};
use sitl_support::channel_log::ChannelLog;
use sitl_support::flight::Vehicle;
use sitl_support::gcs::{Truth, AUTOPILOT};

fn frame(msg: Message, seq: u8) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = msg.encode(seq, &mut out).unwrap();
    out[..n].to_vec()
}

/// A valid whole table that would cut motor 6 and lean on its neighbours: what a forger would
/// send to make a healthy vehicle fly a failure mixer.
fn forged_table(seq: u8) -> Vec<u8> {
    let rows: Vec<MotorFactors> = (0..8)
        .map(|i| {
            let a = (i as f32) * std::f32::consts::FRAC_PI_4;
            MotorFactors {
                throttle: if i == 5 { 0.0 } else { 1.0 },
                roll: -0.5 * a.sin(),
                pitch: 0.5 * a.cos(),
                yaw: if i % 2 == 0 { 0.5 } else { -0.5 },
            }
        })
        .collect();
    let t = FactorTable::new(&rows).unwrap();
    frame(Message::Mixer(MixerUpdate::full(&t, None)), seq)
}

/// A MAVLink connection of our own to SERIAL1, the companion's port, speaking with the
/// companion's ids (the bridge's defaults, 1/191) until the bridge takes the port.
struct CompanionPort {
    stream: TcpStream,
    seq: u8,
    replies: Arc<Mutex<Vec<Message>>>,
    reader: Option<JoinHandle<()>>,
}

impl CompanionPort {
    fn connect(port: u16) -> CompanionPort {
        let stream = TcpStream::connect(("127.0.0.1", port))
            .unwrap_or_else(|e| panic!("SERIAL1 on port {port}: {e}"));
        stream.set_nodelay(true).unwrap();
        let replies = Arc::new(Mutex::new(Vec::new()));
        let sink = replies.clone();
        let read = stream.try_clone().unwrap();
        let reader = std::thread::spawn(move || {
            let mut r = MavlinkReader::new(read);
            loop {
                match r.read_any_message::<MavMessage>() {
                    Ok((h, MavMessage::TUNNEL(t))) if h.component_id == AUTOPILOT => {
                        if let Ok((_, m)) = tunnel::unwrap(&t).and_then(decode) {
                            sink.lock().unwrap().push(m);
                        }
                    }
                    Ok(_) => {}
                    Err(mavlink::error::MessageReadError::Io(_)) => break,
                    Err(_) => {}
                }
            }
        });
        CompanionPort {
            stream,
            seq: 0,
            replies,
            reader: Some(reader),
        }
    }

    fn send_tunnel(&mut self, frame: &[u8], target_system: u8) {
        let header = MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut buf = Vec::new();
        let msg = tunnel::wrap(frame, target_system, AUTOPILOT).unwrap();
        mavlink::write_v2_msg(&mut buf, header, &msg).unwrap();
        self.stream.write_all(&buf).unwrap();
    }

    fn acked(&self, seq: u8) -> bool {
        self.replies
            .lock()
            .unwrap()
            .iter()
            .any(|m| matches!(m, Message::Ack { seq: s, status: 0, .. } if *s == seq))
    }
}

impl Drop for CompanionPort {
    fn drop(&mut self) {
        let _ = self.stream.shutdown(Shutdown::Both);
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
    }
}

/// The script's running count (NFFT_DEBUG 1 reports it with each health tick).
fn refused_count(t: &Truth) -> Option<u32> {
    t.texts_from(AUTOPILOT, " TUNNEL frames refused", 0)
        .last()
        .and_then(|t| t.text.strip_prefix("NFFT: "))
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
}

#[test]
fn a_ground_station_cannot_load_a_mixer_and_the_bridge_still_can() {
    let Some(v) = Vehicle::boot("companion") else {
        return;
    };
    let gcs = &v.gcs;
    let ready = v.wait_scripts();
    assert_eq!(gcs.param_get("NFFT_CSYS"), Some(0.0));
    assert_eq!(gcs.param_get("NFFT_CCMP"), Some(191.0));
    gcs.param_set("NFFT_DEBUG", 1.0);

    // Routing, on the companion's port with its ids, before the bridge takes the port.
    let mut port = CompanionPort::connect(5762 + 10 * v.sitl.instance());
    port.send_tunnel(&frame(Message::Heartbeat, 1), 42);
    let sent_42 = gcs.now_ms();
    gcs.fly_for(1.5);
    assert!(
        port.replies.lock().unwrap().is_empty(),
        "a TUNNEL for system 42 reached the script: {:?}",
        port.replies.lock().unwrap()
    );
    port.send_tunnel(&frame(Message::Heartbeat, 2), 1);
    let sent_1 = gcs.now_ms();
    let acked_1 = gcs.wait_for(2.0, "the ack of a TUNNEL for system 1", |_| port.acked(2));
    drop(port);

    // The ground station (255/190) sends valid failure tables, to the vehicle and to a system
    // 42: the first are refused and counted, the others never reach the script.
    let gcs_from = gcs.now_ms();
    for seq in 0..5u8 {
        gcs.send(&tunnel::wrap(&forged_table(10 + seq), 1, AUTOPILOT).unwrap());
        gcs.send(&tunnel::wrap(&forged_table(20 + seq), 42, AUTOPILOT).unwrap());
        gcs.fly_for(0.05);
    }
    let warned = gcs.wait_for(3.0, "\"NFFT: refused TUNNEL from 255/190\"", |t| {
        !t.texts_from(AUTOPILOT, "NFFT: refused TUNNEL from 255/190", gcs_from)
            .is_empty()
    });
    gcs.wait_for(3.0, "\"NFFT: 5 TUNNEL frames refused\"", |t| {
        !t.texts_from(AUTOPILOT, "NFFT: 5 TUNNEL frames refused", gcs_from)
            .is_empty()
    });
    // One claiming the autopilot's own component: whether ArduPilot hands it to the script
    // or not, it is answered nowhere.
    let own_from = gcs.now_ms();
    for seq in 0..3u8 {
        gcs.send_as(
            1,
            AUTOPILOT,
            &tunnel::wrap(&forged_table(30 + seq), 1, AUTOPILOT).unwrap(),
        );
    }
    gcs.fly_for(2.5);
    let after_own = refused_count(&gcs.truth()).unwrap();
    assert!(
        after_own == 5 || after_own == 8,
        "refused count {after_own} after 3 frames as 1/1"
    );

    // The bridge on SERIAL1 passes its pre-flight (its ids are the script's defaults), and a
    // ground station sends a forged table every 20 ms for 3 s while it runs.
    let (mut bridge, up) = v.start_bridge("bridge");
    gcs.fly_for(2.0);
    let attack_from = gcs.now_ms();
    let forged = 150u32;
    for i in 0..forged {
        gcs.send(&tunnel::wrap(&forged_table(i as u8), 1, AUTOPILOT).unwrap());
        std::thread::sleep(Duration::from_secs_f64(0.02 / gcs.speedup));
    }
    let attack_to = gcs.now_ms();
    let total = after_own + forged;
    let counted = gcs.wait_for(3.0, "every forged frame counted", |t| {
        refused_count(t).is_some_and(|n| n >= total)
    });
    assert_eq!(refused_count(&gcs.truth()), Some(total));
    gcs.fly_for(1.0);
    assert!(bridge.running(), "nfft run exited:\n{}", bridge.output());
    bridge.kill();
    std::thread::sleep(Duration::from_millis(300));

    let t = gcs.truth();
    assert!(
        t.tunnels.is_empty(),
        "the autopilot answered the ground station: {:?}",
        t.tunnels
    );
    let own_texts = t.texts_from(AUTOPILOT, "refused TUNNEL from", 0);
    assert_eq!(own_texts.len(), 1, "warned once: {own_texts:?}");
    let errors = t.texts_from(AUTOPILOT, "Lua", 0);
    assert!(errors.is_empty(), "script errors: {errors:?}");
    drop(t);

    let log = ChannelLog::read(&bridge.tlog, 8);
    let window = (attack_from, attack_to + 1000);
    let acked = log
        .acks
        .iter()
        .filter(|a| a.status == 0 && a.t_ms >= window.0 && a.t_ms <= window.1)
        .count();
    let reports: Vec<_> = log
        .health_reports
        .iter()
        .filter(|(t, _)| *t >= window.0 && *t <= window.1)
        .collect();
    let rejected = log
        .acks
        .iter()
        .filter(|a| a.status != 0 && a.t_ms >= window.0)
        .count();
    let mixer_acks = log
        .acks
        .iter()
        .filter(|a| a.kind == kind::MIXER && a.t_ms >= attack_from)
        .count();
    eprintln!(
        "companion: scripts {:.3} s; TUNNEL for 42 sent {:.3} s, none answered in 1.5 s; for 1 sent {:.3} s, acked {:.3} s; \
         GCS tables from {:.3} s, warned {:.3} s; {after_own} refused after 3 as 1/1 (sent {:.3} s); bridge up {:.3} s; \
         {forged} forged in {:.3}..{:.3} s, all {total} counted by {:.3} s; bridge: {acked} applied acks, {} health reports, \
         {rejected} rejections in the window",
        ready as f64 / 1e3,
        sent_42 as f64 / 1e3,
        sent_1 as f64 / 1e3,
        acked_1 as f64 / 1e3,
        gcs_from as f64 / 1e3,
        warned as f64 / 1e3,
        own_from as f64 / 1e3,
        up as f64 / 1e3,
        attack_from as f64 / 1e3,
        attack_to as f64 / 1e3,
        counted as f64 / 1e3,
        reports.len(),
    );
    gcs.save(&v.sitl.dir);
    // The bridge's heartbeat frames go every 100 ms: about 40 in the window.
    assert!(
        acked >= 25,
        "only {acked} applied acks while the GCS forged"
    );
    assert!(reports.len() >= 3, "{reports:?}");
    assert!(
        reports.iter().all(|(_, h)| h.mixer_state == 0),
        "a mixer was loaded: {reports:?}"
    );
    assert_eq!(
        rejected, 0,
        "the forged frames disturbed the bridge's sequence"
    );
    assert_eq!(
        mixer_acks, 0,
        "no mixer frame was sent by the bridge, none acked"
    );
}
