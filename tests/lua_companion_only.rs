//! nfft_mixer.lua takes TUNNEL frames only from its companion (NFFT_CSYS, NFFT_CCMP), in the
//! ArduPilot API stand-in: a valid table from a ground station, or from a sender claiming to be
//! the autopilot's own component, is refused and counted, and touches neither the mixer, nor
//! the watchdog, nor where replies go. The same table from the companion's ids is applied.

mod lua_support;
use lua_support::*;
use mavlink::dialects::ardupilotmega::{MavMessage, TUNNEL_DATA};
use mavlink::MavHeader;
use nfft::channel::frame::MAX_FRAME;
use nfft::channel::message::kind;
use nfft::channel::{decode, tunnel, Message, MixerUpdate};
use nfft::model::FactorTable;
use nfft::scripting::mavlink_struct::decode_sent;
use nfft::scripting::ScriptHost;

/// The bridge's default ids: the vehicle's system (MAV_SYSID 1), MAV_COMP_ID_ONBOARD_COMPUTER.
const COMPANION: (u8, u8) = (1, 191);
/// A ground station (Mission Planner, QGroundControl, MAVProxy all default to 255/190).
const GCS: (u8, u8) = (255, 190);
/// MAV_COMP_ID_AUTOPILOT1 of the vehicle's own system: never a companion.
const AUTOPILOT: (u8, u8) = (1, 1);

fn enc(msg: Message, seq: u8) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = msg.encode(seq, &mut out).unwrap();
    out[..n].to_vec()
}

fn table(host: &ScriptHost, k: f32) -> FactorTable {
    let mut t = host.state().motors.table().unwrap();
    for (i, r) in t.rows_mut().iter_mut().enumerate() {
        r.throttle = (1.0 - k * i as f32).max(0.0);
    }
    t
}

fn mixer(t: &FactorTable, seq: u8) -> Vec<u8> {
    enc(Message::Mixer(MixerUpdate::full(t, None)), seq)
}

fn tunnel_host(wide: bool, tweak: impl FnOnce(&ScriptHost)) -> ScriptHost {
    let mut host = octa_host(|h| {
        h.set_param("NFFT_TRANSPORT", 1.0);
        tweak(h)
    });
    host.wide_mavlink_struct = wide;
    host
}

fn deliver_from(host: &ScriptHost, (system_id, component_id): (u8, u8), frame: &[u8]) {
    let header = MavHeader {
        system_id: u32::from(system_id),
        component_id,
        sequence: 0,
    };
    assert!(host
        .mavlink_deliver(0, header, &tunnel::wrap(frame, 1, 1).unwrap())
        .unwrap());
}

/// Every TUNNEL the script sent since the last call: (target system, target component, frame).
fn sent(host: &ScriptHost) -> Vec<(u8, u8, Message)> {
    host.mavlink_take()
        .iter()
        .map(|s| {
            let MavMessage::TUNNEL(t) = decode_sent(s.msgid, &s.payload).unwrap() else {
                panic!("the script sent message {} instead of TUNNEL", s.msgid)
            };
            let TUNNEL_DATA {
                target_system,
                target_component,
                ..
            } = t;
            (
                target_system,
                target_component,
                decode(tunnel::unwrap(&t).unwrap()).unwrap().1,
            )
        })
        .collect()
}

#[test]
fn a_table_from_a_ground_station_or_the_autopilots_own_component_is_refused_and_counted() {
    for wide in [false, true] {
        let mut host = tunnel_host(wide, |h| h.set_param("NFFT_DEBUG", 1.0));
        let nominal = host.state().motors.table().unwrap();
        let loads = host.state().motors.loads;
        let t = table(&host, 0.1);
        // Right system with the wrong component, and the other way round, are strangers too.
        let strangers = [GCS, AUTOPILOT, (1, 190), (2, 191)];
        for (i, s) in strangers.iter().enumerate() {
            deliver_from(&host, *s, &mixer(&t, i as u8 + 1));
        }
        host.tick(10);
        host.tick(20);
        assert_eq!(host.state().motors.table().unwrap(), nominal, "wide={wide}");
        assert_eq!(host.state().motors.loads, loads, "not even reloaded");
        assert!(
            sent(&host).is_empty(),
            "no ack, and no sender became the peer"
        );
        let warned = host.state().texts_with("refused").len();
        assert_eq!(warned, 1, "one warning for four: {:?}", host.state().gcs);
        assert_eq!(
            host.state()
                .texts_with("NFFT: refused TUNNEL from 255/190")
                .len(),
            1
        );
        // The watchdog never started: no valid frame ever came, so silence is no news.
        host.tick(1500);
        assert!(host.state().texts_with("companion link").is_empty());
        assert_eq!(
            host.state()
                .texts_with("NFFT: 4 TUNNEL frames refused")
                .len(),
            1,
            "NFFT_DEBUG reports the count: {:?}",
            host.state().gcs
        );
        // The very same table from the companion's ids is applied, and acked to it.
        deliver_from(&host, COMPANION, &mixer(&t, 9));
        host.tick(1510);
        let Message::Mixer(m) = decode(&mixer(&t, 9)).unwrap().1 else {
            panic!()
        };
        assert_eq!(host.state().motors.table().unwrap(), m.apply_to(&nominal));
        assert_eq!(
            sent(&host),
            vec![(
                1,
                191,
                Message::Ack {
                    seq: 9,
                    kind: kind::MIXER,
                    status: 0
                }
            )]
        );
        assert!(host.errors().is_empty(), "{:?}", host.errors());
        assert_texts_fit(&host);
    }
}

/// A ground station that keeps sending cannot keep a failure mixer alive once the companion
/// went silent, nor pull the replies to itself.
#[test]
fn refused_frames_neither_feed_the_watchdog_nor_take_the_replies() {
    let mut host = tunnel_host(false, |_| {});
    let nominal = host.state().motors.table().unwrap();
    let t = table(&host, 0.2);
    deliver_from(&host, COMPANION, &mixer(&t, 1));
    host.tick(10);
    assert_ne!(host.state().motors.table().unwrap(), nominal);
    assert_eq!(sent(&host).len(), 1);
    // The companion falls silent; a GCS sends heartbeats and tables every 20 ms, each with a
    // fresh sequence number, as a spoofer that knows the protocol would.
    let mut seq = 2u8;
    let mut now = 10u64;
    let mut reverted_at = None;
    while now < 1000 {
        now += 10;
        if now.is_multiple_of(20) {
            let frame = if seq.is_multiple_of(2) {
                enc(Message::Heartbeat, seq)
            } else {
                mixer(&table(&host, 0.3), seq)
            };
            deliver_from(&host, GCS, &frame);
            seq += 1;
        }
        host.tick(now);
        if reverted_at.is_none() && host.state().motors.table().unwrap() == nominal {
            reverted_at = Some(now);
        }
        for (sys, comp, m) in sent(&host) {
            assert_eq!((sys, comp), COMPANION, "a reply went elsewhere: {m:?}");
            assert!(
                !matches!(m, Message::Ack { .. }),
                "a refused frame was acked: {m:?}"
            );
        }
    }
    // NFFT_TIMEOUT 0.4 s after the companion's last frame, whatever the GCS sent meanwhile.
    let at = reverted_at.expect("the watchdog restored the nominal mixer");
    assert!((410..=430).contains(&at), "reverted at {at} ms");
    assert_eq!(
        host.state()
            .texts_with("nominal mixer restored: no valid frame")
            .len(),
        1
    );
}

#[test]
fn the_companions_ids_are_parameters_and_component_1_is_refused_whatever_they_say() {
    // A companion on system 7, component 195 (MAV_COMP_ID_ONBOARD_COMPUTER4).
    let mut host = tunnel_host(false, |h| {
        h.set_param("NFFT_CSYS", 7.0);
        h.set_param("NFFT_CCMP", 195.0);
    });
    let nominal = host.state().motors.table().unwrap();
    let t = table(&host, 0.1);
    deliver_from(&host, COMPANION, &mixer(&t, 1));
    host.tick(10);
    assert_eq!(host.state().motors.table().unwrap(), nominal);
    deliver_from(&host, (7, 195), &mixer(&t, 2));
    host.tick(20);
    let applied = host.state().motors.table().unwrap();
    assert_ne!(applied, nominal);
    // NFFT_CCMP 1 set by mistake does not open the channel to whoever claims component 1.
    host.set_param("NFFT_CCMP", 1.0);
    deliver_from(&host, (7, 1), &mixer(&table(&host, 0.3), 3));
    host.tick(30);
    assert_eq!(host.state().motors.table().unwrap(), applied);
    // NFFT_CSYS 0 follows MAV_SYSID, read for each frame.
    let mut host = tunnel_host(false, |h| h.set_param("MAV_SYSID", 3.0));
    deliver_from(&host, COMPANION, &mixer(&t, 1));
    host.tick(10);
    assert_eq!(host.state().motors.table().unwrap(), nominal);
    deliver_from(&host, (3, 191), &mixer(&t, 2));
    host.tick(20);
    assert_ne!(host.state().motors.table().unwrap(), nominal);
}

/// The serial transport is the companion's own wire: it has no sender id, and the rule does
/// not apply there. A refused TUNNEL frame costs the serial frames nothing.
#[test]
fn the_serial_transport_is_unaffected() {
    let mut host = octa_host(|h| h.set_param("NFFT_TRANSPORT", 2.0));
    let nominal = host.state().motors.table().unwrap();
    let t = table(&host, 0.1);
    deliver_from(&host, GCS, &mixer(&table(&host, 0.3), 1));
    host.serial_push(0, &mixer(&t, 2)).unwrap();
    host.tick(10);
    host.tick(20);
    let Message::Mixer(m) = decode(&mixer(&t, 2)).unwrap().1 else {
        panic!()
    };
    assert_eq!(host.state().motors.table().unwrap(), m.apply_to(&nominal));
    assert_eq!(acks(&host), vec![(2, kind::MIXER, 0)]);
    assert!(host.mavlink_take().is_empty());
}

/// A flood from a stranger (the receive queue kept full, 25 deep) costs each loop a bounded
/// number of instructions, and the companion's frames among it are still applied and acked.
#[test]
fn a_flood_of_refused_frames_stays_inside_the_budget_and_the_companion_gets_through() {
    const AIM: u32 = 6000;
    let mut host = octa_host_with(true, |h| h.set_param("NFFT_TRANSPORT", 1.0));
    let t = table(&host, 0.1);
    let forged = mixer(&table(&host, 0.3), 200);
    let mut acked = Vec::new();
    let mut now = 0;
    for seq in 1..=40u8 {
        // Seven strangers' frames, then the companion's, every loop: the script pops 8 a loop.
        for _ in 0..7 {
            deliver_from(&host, GCS, &forged);
        }
        deliver_from(&host, COMPANION, &mixer(&t, seq));
        now += 10;
        host.tick(now);
        acked.extend(sent(&host).into_iter().filter_map(|(_, _, m)| match m {
            Message::Ack { seq, status, .. } => Some((seq, status)),
            _ => None,
        }));
    }
    assert_eq!(host.state().mavlink.dropped, 0);
    assert_eq!(acked, (1..=40u8).map(|s| (s, 0)).collect::<Vec<_>>());
    let st = host.instructions(MIXER).unwrap();
    eprintln!("{MIXER} under a flood: {st:?}");
    assert!(st.exact);
    assert!(
        st.load <= AIM && st.callback_peak <= AIM,
        "load {} and loop peak {} VM instructions, aim {AIM}",
        st.load,
        st.callback_peak
    );
}
