//! The TUNNEL transport against a third-party MAVLink implementation: frames that pymavlink
//! wraps in TUNNEL reach nfft_mixer.lua (through the mavlink crate and the stand-in's
//! mavlink_message_t) and are applied; the acks the script sends back with
//! `mavlink:send_chan` are TUNNEL messages pymavlink decodes to the same frame bytes.

mod lua_support;
mod pymavlink_support;

use lua_support::*;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use nfft::channel::frame::MAX_FRAME;
use nfft::channel::message::kind;
use nfft::channel::{decode, tunnel, Message, MixerUpdate};
use nfft::scripting::mavlink_struct::decode_sent;
use std::process::Command;

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn py(python: &std::path::Path, args: &[String]) -> serde_json::Value {
    let out = Command::new(python)
        .arg(pymavlink_support::script("tunnel.py"))
        .args(args)
        .output()
        .expect("run tunnel.py");
    assert!(
        out.status.success(),
        "tunnel.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("tunnel.py prints JSON")
}

#[test]
fn pymavlink_tunnel_frames_are_applied_and_acks_decode_in_pymavlink() {
    let Some(python) = pymavlink_support::python() else {
        return;
    };
    let mut host = octa_host(|h| h.set_param("NFFT_TRANSPORT", 1.0));
    let mut table = host.state().motors.table().unwrap();
    table.rows_mut()[4].throttle = 0.0;
    let mut frames = Vec::new();
    for (seq, msg) in [
        (
            1u8,
            Message::Mixer(MixerUpdate::full(&table, Some([0.0, 0.25, -0.5]))),
        ),
        (
            2,
            Message::FeedForward {
                accel_ned_mss: [0.5, 0.0, 0.0],
            },
        ),
        (3, Message::Heartbeat),
    ] {
        let mut out = [0u8; MAX_FRAME];
        let n = msg.encode(seq, &mut out).unwrap();
        frames.push(out[..n].to_vec());
    }
    let mut args = vec!["encode".to_string()];
    args.extend(frames.iter().map(|f| hex(f)));
    let wires = py(&python, &args);
    let mut now = 0;
    for w in wires.as_array().unwrap() {
        let bytes = unhex(w.as_str().unwrap());
        let (header, msg) = MavlinkReader::new(&bytes[..])
            .read_any_message::<MavMessage>()
            .expect("the crate reads pymavlink's TUNNEL");
        assert!(matches!(msg, MavMessage::TUNNEL(_)));
        assert!(host.mavlink_deliver(0, header, &msg).unwrap());
        now += 10;
        host.tick(now);
    }
    let Message::Mixer(m) = decode(&frames[0]).unwrap().1 else {
        panic!()
    };
    assert_eq!(host.state().motors.table().unwrap(), m.apply_to(&table));
    assert_eq!(host.state().accel_offset_ned_mss(), [0.5, 0.0, 0.0]);
    // The script's acks, put on the wire by the mavlink crate, read back by pymavlink.
    let mut wire = Vec::new();
    let mut expected = Vec::new();
    for s in host.mavlink_take() {
        let msg = decode_sent(s.msgid, &s.payload).unwrap();
        let MavMessage::TUNNEL(t) = &msg else {
            panic!("script sent {msg:?}")
        };
        expected.push(hex(tunnel::unwrap(t).unwrap()));
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        mavlink::write_versioned_msg(&mut wire, MavlinkVersion::V2, header, &msg).unwrap();
    }
    let got = py(&python, &["decode".to_string(), hex(&wire)]);
    let got = got.as_array().unwrap();
    assert_eq!(got.len(), 3, "{got:?}");
    for (g, e) in got.iter().zip(&expected) {
        assert_eq!(g["payload_type"], 0);
        assert_eq!(
            (g["target_system"].as_u64(), g["target_component"].as_u64()),
            (Some(1), Some(191))
        );
        assert_eq!(g["frame"].as_str().unwrap(), e);
    }
    let acks: Vec<_> = expected
        .iter()
        .map(|e| decode(&unhex(e)).unwrap().1)
        .collect();
    assert_eq!(
        acks,
        vec![
            Message::Ack {
                seq: 1,
                kind: kind::MIXER,
                status: 0
            },
            Message::Ack {
                seq: 2,
                kind: kind::FEEDFORWARD,
                status: 0
            },
            Message::Ack {
                seq: 3,
                kind: kind::HEARTBEAT,
                status: 0
            }
        ]
    );
}
