//! nfft_mixer.lua in a real Lua 5.3 VM against the ArduPilot API stand-in: nominal set-up,
//! round trips from the Rust encoder, rejections counted, watchdog, feed-forward refresh, the
//! TUNNEL transport, and the Rust sender driving the script in a closed loop.

mod lua_support;
use lua_support::*;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::MavHeader;
use nfft::channel::frame::{encode_frame, MAX_FRAME};
use nfft::channel::message::kind;
use nfft::channel::{
    decode, tunnel, AckStatus, EtaReport, Health, Message, MixerUpdate, Uplink, UplinkConfig,
};
use nfft::model::{FactorTable, MotorFactors};
use nfft::scripting::mavlink_struct::decode_sent;
use nfft::scripting::ScriptHost;

fn enc(msg: Message, seq: u8) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = msg.encode(seq, &mut out).unwrap();
    out[..n].to_vec()
}

fn custom_table(host: &ScriptHost, k: f32) -> FactorTable {
    let mut t = host.state().motors.table().unwrap();
    for (i, r) in t.rows_mut().iter_mut().enumerate() {
        r.throttle = (1.0 - k * i as f32).max(0.0);
        r.yaw *= 1.0 + k;
    }
    t
}

fn health(host: &ScriptHost) -> Health {
    replies(host)
        .into_iter()
        .filter_map(|m| {
            if let Message::Health(h) = m {
                Some(h)
            } else {
                None
            }
        })
        .next_back()
        .expect("a health report")
}

#[test]
fn boot_installs_the_plus_octa_factors_of_ap_motors_matrix() {
    let host = octa_host(|_| {});
    let st = host.state();
    assert!(st.motors.initialized);
    assert_eq!(st.motors.added.len(), 8);
    // Testing order as AP_MotorsMatrix::setup_octa_matrix gives it for PLUS.
    assert_eq!(
        st.motors.added.iter().map(|m| m.1).collect::<Vec<_>>(),
        vec![1, 5, 2, 4, 8, 6, 7, 3]
    );
    let t = st.motors.table().unwrap();
    let r = |i: usize| t.rows()[i];
    assert_eq!((r(0).throttle, r(0).pitch, r(0).yaw), (1.0, 0.5, -0.5)); // motor 1, front, CW
    assert!(r(0).roll.abs() < 1e-7);
    assert_eq!((r(6).roll, r(6).yaw), (0.5, -0.5)); // motor 7 at -90 deg (left): rolls right
    assert!((r(2).roll + 0.353_553_4).abs() < 1e-6 && (r(2).pitch - 0.353_553_4).abs() < 1e-6); // motor 3, 45 deg
    assert!(!st.texts_with("mixer ready, 8 motors").is_empty());
}

#[test]
fn motors_dynamic_is_missing_without_frame_class_17() {
    let mut host = ScriptHost::new().unwrap();
    host.load_parm_file(format!("{ROOT}/params/sitl-octa.parm"))
        .unwrap();
    host.set_param("FRAME_CLASS", 3.0);
    host.add_serial_port(0);
    let err = host
        .load_file(format!("{ROOT}/lua/{MIXER}"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("FRAME_CLASS"), "{err}");
    assert!(!host.state().texts_with("Lua: nfft_mixer.lua").is_empty());
}

#[test]
fn rust_encoder_to_lua_decoder_to_factors_applied() {
    let mut host = octa_host(|_| {});
    let want = custom_table(&host, 0.05);
    let frame = enc(
        Message::Mixer(MixerUpdate::full(&want, Some([0.3, -0.2, 0.1]))),
        7,
    );
    host.serial_push(0, &frame).unwrap();
    host.tick(10);
    let (_, sent) = decode(&frame).unwrap();
    let Message::Mixer(m) = sent else { panic!() };
    assert_eq!(
        host.state().motors.table().unwrap(),
        m.apply_to(&want),
        "the Lua side loaded other values than Rust decodes"
    );
    let got = host.state().motors.table().unwrap();
    for (a, b) in got.rows().iter().zip(want.rows()) {
        assert!((a.throttle - b.throttle).abs() <= 2.5e-4 && (a.yaw - b.yaw).abs() <= 2.5e-4);
    }
    assert_eq!(host.state().accel_offset_ned_mss(), [0.3, -0.2, 0.1]);
    assert_eq!(
        acks(&host),
        vec![(7, kind::MIXER, AckStatus::Applied as u8)]
    );
}

#[test]
fn corrupted_truncated_replayed_out_of_order_and_oversized_frames_are_rejected_and_counted() {
    let mut host = octa_host(|_| {});
    let nominal = host.state().motors.table().unwrap();
    let good = enc(
        Message::FeedForward {
            accel_ned_mss: [0.5, 0.0, 0.0],
        },
        10,
    );
    // Corrupted: one payload bit flipped.
    let mut corrupt = enc(
        Message::Mixer(MixerUpdate::full(&custom_table(&host, 0.1), None)),
        11,
    );
    corrupt[12] ^= 0x10;
    // Truncated: a mixer frame cut short, followed straight away by a good frame.
    let cut = enc(
        Message::Mixer(MixerUpdate::full(&custom_table(&host, 0.2), None)),
        12,
    );
    let truncated = &cut[..cut.len() - 7];
    // Oversized: length byte above the 119-byte maximum.
    let mut oversized = vec![0xFA, 1, kind::FEEDFORWARD, 13, 200];
    oversized.extend_from_slice(&[0u8; 40]);
    let mut stream = Vec::new();
    stream.extend_from_slice(&corrupt);
    stream.extend_from_slice(truncated);
    stream.extend_from_slice(&good);
    stream.extend_from_slice(&oversized);
    host.serial_push(0, &stream).unwrap();
    host.tick(10);
    let replayed = good.clone();
    let out_of_order = enc(Message::Heartbeat, 9);
    host.serial_push(0, &replayed).unwrap();
    host.serial_push(0, &out_of_order).unwrap();
    host.tick(20);
    let a = acks(&host);
    assert_eq!(
        a,
        vec![
            (10, kind::FEEDFORWARD, 0),
            (10, kind::FEEDFORWARD, AckStatus::StaleSeq as u8),
            (9, kind::HEARTBEAT, AckStatus::StaleSeq as u8)
        ]
    );
    assert_eq!(
        host.state().motors.table().unwrap(),
        nominal,
        "no bad frame may touch the mixer"
    );
    assert_eq!(host.state().accel_offset_ned_mss(), [0.5, 0.0, 0.0]);
    // Heartbeats keep the link alive until the health report at 1 s.
    for t in (100..=1000).step_by(100) {
        host.serial_push(0, &enc(Message::Heartbeat, 20 + (t / 100) as u8))
            .unwrap();
        host.tick(t);
    }
    let h = health(&host);
    assert_eq!(h.frames_good, 13, "{h:?}");
    assert_eq!(h.frames_rejected, 2, "{h:?}");
    assert!(
        h.frames_bad >= 3,
        "corrupt, truncated and oversized frames: {h:?}"
    );
    assert_eq!(h.last_reject, AckStatus::StaleSeq as u8);
    assert_eq!(h.mixer_state, 1, "feed-forward is active");
}

#[test]
fn watchdog_reverts_to_nominal_and_clears_feedforward_on_silence() {
    let mut host = octa_host(|_| {});
    let nominal = host.state().motors.table().unwrap();
    let t = custom_table(&host, 0.1);
    host.serial_push(
        0,
        &enc(
            Message::Mixer(MixerUpdate::full(&t, Some([0.0, 1.0, 0.0]))),
            1,
        ),
    )
    .unwrap();
    host.tick(10);
    assert_ne!(host.state().motors.table().unwrap(), nominal);
    host.tick(400); // 390 ms of silence: still inside NFFT_TIMEOUT = 0.4 s
    assert_ne!(host.state().motors.table().unwrap(), nominal);
    host.tick(420);
    let st = host.state();
    assert_eq!(st.motors.table().unwrap(), nominal);
    assert_eq!(
        st.accel_offset_ned_mss(),
        [0.0; 3],
        "feed-forward cleared explicitly, not left to the 3 s lapse"
    );
    let texts = st.texts_with("nominal mixer restored: no valid frame 0.40s");
    assert_eq!(texts.len(), 1);
    assert_eq!(texts[0].severity, 4);
    assert!(
        texts[0].time_ms > 400 && texts[0].time_ms <= 420,
        "{:?}",
        texts[0]
    );
    drop(st);
    host.tick(1200);
    assert_eq!(health(&host).watchdog_trips, 1);
    // A fresh companion (sequence restarted) is accepted again after the trip.
    host.serial_push(0, &enc(Message::Mixer(MixerUpdate::full(&t, None)), 0))
        .unwrap();
    host.tick(1210);
    assert_ne!(host.state().motors.table().unwrap(), nominal);
}

#[test]
fn watchdog_timeout_is_the_nfft_timeout_parameter() {
    let mut host = octa_host(|h| h.set_param("NFFT_TIMEOUT", 2.0));
    let nominal = host.state().motors.table().unwrap();
    host.serial_push(
        0,
        &enc(
            Message::Mixer(MixerUpdate::full(&custom_table(&host, 0.1), None)),
            1,
        ),
    )
    .unwrap();
    host.tick(10);
    host.tick(1900);
    assert_ne!(host.state().motors.table().unwrap(), nominal);
    host.tick(2100);
    assert_eq!(host.state().motors.table().unwrap(), nominal);
}

#[test]
fn feedforward_is_refreshed_before_the_3_s_fallback() {
    let mut host = octa_host(|_| {});
    host.serial_push(
        0,
        &enc(
            Message::FeedForward {
                accel_ned_mss: [0.0, 0.0, -1.5],
            },
            1,
        ),
    )
    .unwrap();
    host.tick(10);
    for (i, t) in (100..=10_000).step_by(100).enumerate() {
        host.serial_push(0, &enc(Message::Heartbeat, 2 + (i % 100) as u8))
            .unwrap();
        host.tick(t);
        assert_eq!(
            host.state().accel_offset_ned_mss(),
            [0.0, 0.0, -1.5],
            "at {t} ms"
        );
        // Re-issued every loop: AC_PosControl advances the offset target as a trajectory
        // between calls, so a stale call lets the position offset drift.
        let set_ms = host.state().offset.unwrap().set_ms;
        assert!(
            t - set_ms <= 10,
            "last set_posvelaccel_offset at {set_ms} ms, now {t} ms"
        );
    }
}

#[test]
fn disabled_channel_flies_nominal_and_says_why() {
    let mut host = octa_host(|h| h.set_param("NFFT_ENABLE", 0.0));
    let nominal = host.state().motors.table().unwrap();
    host.serial_push(
        0,
        &enc(
            Message::Mixer(MixerUpdate::full(&custom_table(&host, 0.1), None)),
            1,
        ),
    )
    .unwrap();
    host.tick(10);
    assert_eq!(host.state().motors.table().unwrap(), nominal);
    assert_eq!(
        acks(&host),
        vec![(1, kind::MIXER, AckStatus::Disabled as u8)]
    );
    assert!(!host.state().texts_with("channel disabled").is_empty());
}

fn tunnel_host(wide: bool) -> ScriptHost {
    let mut host = octa_host(|h| h.set_param("NFFT_TRANSPORT", 1.0));
    host.wide_mavlink_struct = wide;
    host
}

/// The acks the script sent over TUNNEL since the last call.
fn tunnel_acks(host: &ScriptHost) -> Vec<(u8, u8, u8)> {
    tunnel_replies(host)
        .into_iter()
        .filter_map(|m| match m {
            Message::Ack { seq, kind, status } => Some((seq, kind, status)),
            _ => None,
        })
        .collect()
}

fn tunnel_replies(host: &ScriptHost) -> Vec<Message> {
    host.mavlink_take()
        .iter()
        .map(|s| {
            let MavMessage::TUNNEL(t) = decode_sent(s.msgid, &s.payload).unwrap() else {
                panic!("the script sent message {} instead of TUNNEL", s.msgid)
            };
            decode(tunnel::unwrap(&t).unwrap()).unwrap().1
        })
        .collect()
}

/// A TUNNEL from the companion: the vehicle's system id, MAV_COMP_ID_ONBOARD_COMPUTER (the
/// bridge's defaults, and what NFFT_CSYS 0 and NFFT_CCMP 191 accept).
fn deliver(host: &ScriptHost, frame: &[u8]) -> bool {
    let header = MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 0,
    };
    host.mavlink_deliver(0, header, &tunnel::wrap(frame, 1, 1).unwrap())
        .unwrap()
}

#[test]
fn tunnel_transport_applies_frames_and_acks_over_mavlink_in_both_struct_layouts() {
    for wide in [false, true] {
        let mut host = tunnel_host(wide);
        // (queue length, number of message ids), the order lua_mavlink_init reads them in.
        assert_eq!(host.state().mavlink.init, Some((25, 1)));
        assert_eq!(host.state().mavlink.rx_ids, vec![385]);
        let t = custom_table(&host, 0.07);
        let frame = enc(Message::Mixer(MixerUpdate::full(&t, None)), 3);
        assert!(deliver(&host, &frame));
        host.tick(10);
        let Message::Mixer(m) = decode(&frame).unwrap().1 else {
            panic!()
        };
        assert_eq!(
            host.state().motors.table().unwrap(),
            m.apply_to(&t),
            "wide={wide}"
        );
        let sent = host.mavlink_take();
        let acks: Vec<_> = sent
            .iter()
            .map(|s| {
                assert_eq!((s.chan, s.msgid), (0, 385));
                let MavMessage::TUNNEL(t) = decode_sent(s.msgid, &s.payload).unwrap() else {
                    panic!()
                };
                assert_eq!(
                    (t.target_system, t.target_component),
                    (1, 191),
                    "ack goes back to the sender"
                );
                decode(tunnel::unwrap(&t).unwrap()).unwrap().1
            })
            .collect();
        assert_eq!(
            acks,
            vec![Message::Ack {
                seq: 3,
                kind: kind::MIXER,
                status: 0
            }],
            "wide={wide}"
        );
        assert!(
            host.serial_take(0).unwrap().is_empty(),
            "TUNNEL-only transport writes nothing to the UART"
        );
    }
}

#[test]
fn unpaced_burst_overflows_the_script_queue_and_the_paced_sender_does_not() {
    // mavlink:init(25, 1): a burst of 40 back-to-back messages loses what is past the queue's
    // 25, and the 25 it holds are all answered, a few per loop as the budget allows.
    let mut host = tunnel_host(false);
    let mut queued = 0;
    for seq in 0..40u8 {
        queued += deliver(&host, &enc(Message::Heartbeat, seq)) as usize;
    }
    assert_eq!(queued, 25);
    assert_eq!(host.state().mavlink.dropped, 15);
    let mut answered = Vec::new();
    for now in (10..=200).step_by(10) {
        host.tick(now);
        let a = tunnel_acks(&host);
        assert!(a.len() <= 2, "at {now} ms: {a:?} (two frames a loop)");
        answered.extend(a);
    }
    assert_eq!(
        answered,
        (0..25u8)
            .map(|s| (s, kind::HEARTBEAT, 0))
            .collect::<Vec<_>>()
    );
    // The sender's pacing (one frame per 20 ms) against a 10 ms script loop loses nothing.
    let mut host = tunnel_host(false);
    let mut up = Uplink::new(UplinkConfig::default());
    up.set_table(&custom_table(&host, 0.05)).unwrap();
    let mut sent = 0;
    let mut replies = nfft::channel::transport::ReplyStats::default();
    for now in (0..2000).step_by(5) {
        if let Some(f) = up.poll(now) {
            assert!(deliver(&host, f));
            sent += 1;
        }
        host.tick(now);
        for s in host.mavlink_take() {
            let msg = decode_sent(s.msgid, &s.payload).unwrap();
            assert!(nfft::channel::transport::feed_mavlink(
                &mut up,
                now,
                &msg,
                &mut replies
            ));
        }
    }
    assert_eq!(replies.undecodable, 0);
    assert_eq!(host.state().mavlink.dropped, 0);
    assert!(sent > 10);
    let st = up.stats();
    assert_eq!(st.ack_timeouts, 0, "{st:?}");
    assert_eq!(st.acks_applied, sent, "{st:?}");
}

/// The Rust sender and the script in a closed loop over the UART, as the bridge will run them.
#[test]
fn uplink_drives_the_script_through_patches_a_link_loss_and_recovery() {
    let mut host = octa_host(|_| {});
    let nominal = host.state().motors.table().unwrap();
    let mut up = Uplink::new(UplinkConfig::default());
    let mut t = custom_table(&host, 0.05);
    up.set_table(&t).unwrap();
    up.set_feedforward([0.1, 0.2, 0.3]).unwrap();
    let mut link_ok = true;
    let run = |host: &mut ScriptHost, up: &mut Uplink, from: u64, to: u64, link_ok: bool| {
        for now in (from..to).step_by(5) {
            if let Some(f) = up.poll(now) {
                if link_ok {
                    host.serial_push(0, f).unwrap();
                }
            }
            host.tick(now);
            for m in replies(host) {
                if link_ok {
                    up.on_reply(now, &m);
                }
            }
        }
    };
    run(&mut host, &mut up, 0, 500, link_ok);
    assert_eq!(
        host.state().motors.table().unwrap(),
        nfft::channel::uplink::quantised(&t)
    );
    assert_eq!(
        up.applied_table(),
        Some(&nfft::channel::uplink::quantised(&t))
    );
    assert_eq!(host.state().accel_offset_ned_mss(), [0.1, 0.2, 0.3]);
    // Motor 4 fails: only its row and two neighbours change, sent as a patch.
    t.rows_mut()[3] = MotorFactors::default();
    t.rows_mut()[2].throttle = 0.9;
    t.rows_mut()[4].throttle = 0.9;
    up.set_table(&t).unwrap();
    let sent_before = up.stats().frames_sent;
    run(&mut host, &mut up, 500, 1000, link_ok);
    assert_eq!(
        host.state().motors.table().unwrap().rows()[3],
        MotorFactors::default()
    );
    assert_eq!(
        host.state().motors.table().unwrap(),
        up.applied_table().copied().unwrap()
    );
    assert!(up.stats().frames_sent > sent_before);
    // Link lost for a second: the script reverts, the sender notices.
    link_ok = false;
    run(&mut host, &mut up, 1000, 2000, link_ok);
    assert_eq!(host.state().motors.table().unwrap(), nominal);
    assert!(!up.link_up(2000));
    assert!(
        up.applied_table().is_none(),
        "after a loss the sender must not patch a base the script dropped"
    );
    // Link back: the sender re-sends the whole table and feed-forward.
    link_ok = true;
    run(&mut host, &mut up, 2000, 2500, link_ok);
    assert_eq!(
        host.state().motors.table().unwrap().rows()[3],
        MotorFactors::default()
    );
    assert_eq!(host.state().accel_offset_ned_mss(), [0.1, 0.2, 0.3]);
    assert!(up.link_up(2500));
    let h = up.stats().remote_health.unwrap();
    assert_eq!(h.watchdog_trips, 1);
    assert!(host.errors().is_empty());
}

#[test]
fn revert_command_restores_nominal_on_request() {
    let mut host = octa_host(|_| {});
    let nominal = host.state().motors.table().unwrap();
    host.serial_push(
        0,
        &enc(
            Message::Mixer(MixerUpdate::full(
                &custom_table(&host, 0.1),
                Some([1.0, 0.0, 0.0]),
            )),
            1,
        ),
    )
    .unwrap();
    host.tick(10);
    let mut raw = [0u8; MAX_FRAME];
    let n = encode_frame(kind::REVERT, 2, &[], &mut raw).unwrap();
    host.serial_push(0, &raw[..n]).unwrap();
    host.tick(20);
    assert_eq!(host.state().motors.table().unwrap(), nominal);
    assert_eq!(host.state().accel_offset_ned_mss(), [0.0; 3]);
    assert!(!host
        .state()
        .texts_with("nominal mixer restored: companion request")
        .is_empty());
}

#[test]
fn tunnel_messages_of_another_payload_type_are_left_alone() {
    use mavlink::dialects::ardupilotmega::MavTunnelPayloadType;
    let mut host = tunnel_host(false);
    let nominal = host.state().motors.table().unwrap();
    let frame = enc(
        Message::Mixer(MixerUpdate::full(&custom_table(&host, 0.1), None)),
        1,
    );
    let MavMessage::TUNNEL(mut t) = tunnel::wrap(&frame, 1, 1).unwrap() else {
        panic!()
    };
    t.payload_type = MavTunnelPayloadType::MAV_TUNNEL_PAYLOAD_TYPE_MODALAI_REMOTE_OSD;
    let header = MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 0,
    };
    assert!(host
        .mavlink_deliver(0, header, &MavMessage::TUNNEL(t))
        .unwrap());
    host.tick(10);
    assert_eq!(host.state().motors.table().unwrap(), nominal);
    assert!(host.mavlink_take().is_empty(), "not ours: not even acked");
}

#[test]
fn frames_split_across_uart_reads_are_reassembled() {
    // A TCP socket (SITL's SERIAL2) or a UART delivers a frame in arbitrary pieces.
    let mut host = octa_host(|_| {});
    let mut stream = Vec::new();
    let mut tables = Vec::new();
    for seq in 1..=20u8 {
        let t = custom_table(&host, 0.01 * seq as f32);
        tables.push(t);
        stream.extend(enc(Message::Mixer(MixerUpdate::full(&t, None)), seq));
    }
    let mut now = 0;
    let mut applied = Vec::new();
    for (i, piece) in stream.chunks(7).enumerate() {
        host.serial_push(0, piece).unwrap();
        if i % 3 == 0 {
            now += 10;
            host.tick(now);
            applied.extend(acks(&host));
        }
    }
    now += 10;
    host.tick(now);
    applied.extend(acks(&host));
    assert_eq!(applied.len(), 20);
    assert!(applied.iter().all(|a| a.2 == 0), "{applied:?}");
    let Message::Mixer(m) = decode(&enc(
        Message::Mixer(MixerUpdate::full(&tables[19], None)),
        20,
    ))
    .unwrap()
    .1
    else {
        panic!()
    };
    assert_eq!(
        host.state().motors.table().unwrap(),
        m.apply_to(&tables[19])
    );
}

/// A whole table with feed-forward: the heaviest frame an octa applies (every row decoded,
/// bounds-checked and loaded, the offset set).
fn heavy(host: &ScriptHost, seq: u8) -> Vec<u8> {
    let t = custom_table(host, 0.01 * f32::from(seq % 8));
    enc(
        Message::Mixer(MixerUpdate::full(&t, Some([0.25, -0.5, 0.1]))),
        seq,
    )
}

/// Everything at once, the way a loop can meet it on a real vehicle: a TUNNEL peer, four heavy
/// frames waiting on the UART and four in the TUNNEL queue, replies refused by a full TX buffer
/// while the health report falls due, an injection, marker garbage, the watchdog. Returns the
/// seqs answered, on either transport.
fn heavy_session(host: &mut ScriptHost) -> Vec<u8> {
    let mut answered = Vec::new();
    let collect = |host: &ScriptHost, answered: &mut Vec<u8>| {
        answered.extend(acks(host).iter().map(|a| a.0));
        answered.extend(tunnel_acks(host).iter().map(|a| a.0));
    };
    assert!(deliver(host, &enc(Message::Heartbeat, 1)));
    host.tick(10);
    collect(host, &mut answered);
    for seq in 2..6 {
        host.serial_push(0, &heavy(host, seq)).unwrap();
    }
    // Between the tables, η̂ naming different motors each time: each is logged and announced.
    for seq in 6..10 {
        let frame = if seq % 2 == 1 {
            let mut eta = [1.0; 8];
            eta[usize::from(seq) % 8] = 0.0;
            eta[(usize::from(seq) + 3) % 8] = 0.55;
            enc(Message::Eta(EtaReport::new(&eta).unwrap()), seq)
        } else {
            heavy(host, seq)
        };
        assert!(deliver(host, &frame));
    }
    for now in (20..=100).step_by(10) {
        host.tick(now);
        collect(host, &mut answered);
    }
    // The link's TX buffer is full: replies wait (and the health report at 1 s with them).
    host.tick(980);
    collect(host, &mut answered);
    host.state_mut().mavlink.tx_capacity = 0;
    for seq in 10..14 {
        assert!(deliver(host, &heavy(host, seq)));
    }
    host.serial_push(0, &heavy(host, 14)).unwrap();
    host.tick(990);
    host.tick(1000);
    host.state_mut().mavlink.tx_capacity = 8192;
    for now in (1010..=1100).step_by(10) {
        host.tick(now);
        collect(host, &mut answered);
    }
    // An injection through nfft_inject.lua, then garbage that is all markers.
    host.set_param("NFFI_ENABLE", 1.0);
    let mut out = [0u8; MAX_FRAME];
    let n = Message::Inject {
        motor: 3,
        effectiveness: 0.5,
        duration_ms: 100,
    }
    .encode(15, &mut out)
    .unwrap();
    host.serial_push(0, &out[..n]).unwrap();
    for now in (1110..=1300).step_by(10) {
        host.tick(now);
        collect(host, &mut answered);
    }
    host.serial_push(0, &[0xFA; 512]).unwrap();
    for now in (1310..=1500).step_by(10) {
        host.tick(now);
        collect(host, &mut answered);
    }
    // Silence: the watchdog restores the nominal mixer.
    host.tick(2100);
    collect(host, &mut answered);
    answered
}

/// AP_Scripting removes a script whose load or one callback runs past SCR_VM_I_COUNT VM
/// instructions (10,000 by default), and pcall cannot save it. Counted exactly, the heaviest
/// load and loop stay well inside, whatever arrives.
#[test]
fn load_and_every_loop_stay_well_inside_the_default_instruction_budget() {
    const AIM: u32 = 6000;
    // Named floats at NFFT_GCS_HZ's top rate, so a publication falls in the heaviest loops.
    let mut host = octa_host_with(true, |h| {
        h.set_param("NFFT_TRANSPORT", 2.0);
        h.set_param("NFFT_GCS_HZ", 10.0);
    });
    let answered = heavy_session(&mut host);
    assert!(
        host.state().texts_with("NFFT: failure mixer, M").len() >= 2,
        "the η̂ frames were announced"
    );
    assert!(host.state().log_of("NFFT").count() >= 10);
    assert!(host.errors().is_empty(), "{:?}", host.errors());
    for seq in 1..=15u8 {
        assert!(
            answered.contains(&seq),
            "frame {seq} never answered: {answered:?}"
        );
    }
    assert!(!host
        .state()
        .texts_with("nominal mixer restored: no valid frame")
        .is_empty());
    for name in [MIXER, INJECT] {
        let st = host.instructions(name).unwrap();
        eprintln!("{name}: {st:?}");
        assert!(st.exact, "{name}: counts are not exact");
        assert!(st.callbacks > 50, "{name}: {st:?}");
        assert!(
            st.load <= AIM && st.callback_peak <= AIM,
            "{name}: load {} and loop peak {} VM instructions, aim {AIM} of the default 10,000",
            st.load,
            st.callback_peak
        );
    }
    assert!(host.peak_instructions() <= AIM);
    assert_texts_fit(&host);
}

/// The same session with half the default budget: the margin is real, nothing is removed.
#[test]
fn the_heaviest_session_survives_half_the_default_budget() {
    let mut host = octa_host(|h| {
        h.set_param("NFFT_TRANSPORT", 2.0);
        h.set_param("NFFT_GCS_HZ", 10.0);
        h.set_param("SCR_VM_I_COUNT", 5000.0);
    });
    let answered = heavy_session(&mut host);
    assert!(host.errors().is_empty(), "{:?}", host.errors());
    assert!(host.is_running(MIXER) && host.is_running(INJECT));
    assert!((1..=15u8).all(|s| answered.contains(&s)), "{answered:?}");
}

/// ArduPilot's Lua is built with room for 100 local variables per function (SITL says "too
/// many local variables (limit is 100) in main function" and never runs the script); stock
/// Lua 5.3, which these tests run, allows 200. Declaring 100 ahead of the script leaves it
/// exactly ArduPilot's room.
#[test]
fn each_script_fits_arducopters_limit_of_100_local_variables() {
    let pad = |n: usize| -> String {
        let names: Vec<String> = (0..n).map(|i| format!("_pad{i}")).collect();
        format!("local {}; ", names.join(", "))
    };
    let lua = mlua::Lua::new();
    for name in [MIXER, INJECT] {
        let src = std::fs::read_to_string(format!("{ROOT}/lua/{name}")).unwrap();
        assert!(lua.load(src.as_str()).into_function().is_ok());
        if let Err(e) = lua
            .load(format!("{}{src}", pad(100)).as_str())
            .into_function()
        {
            panic!("{name} needs more than ArduPilot's 100 locals: {e}");
        }
        // The padding counts against the same limit (so the check above can fail).
        assert!(lua
            .load(format!("{}{src}", pad(200)).as_str())
            .into_function()
            .is_err());
    }
}

/// mavlink:send_chan returns false when the link's TX buffer is full. The reply is kept and
/// sent on a later loop, in order; one that waits longer than the companion would (150 ms) is
/// dropped and counted, said once as a warning and, with NFFT_DEBUG 1, in the debug report.
#[test]
fn tunnel_replies_refused_by_a_full_tx_buffer_are_retried_then_counted_as_lost() {
    let mut host = octa_host(|h| {
        h.set_param("NFFT_TRANSPORT", 1.0);
        h.set_param("NFFT_DEBUG", 1.0);
    });
    host.state_mut().mavlink.tx_capacity = 0;
    assert!(deliver(&host, &enc(Message::Heartbeat, 1)));
    assert!(deliver(&host, &enc(Message::Heartbeat, 2)));
    host.tick(10);
    assert!(tunnel_acks(&host).is_empty());
    assert!(host.state().mavlink.tx_full >= 1);
    host.state_mut().mavlink.tx_capacity = 8192;
    host.tick(20);
    assert_eq!(
        tunnel_acks(&host),
        vec![(1, kind::HEARTBEAT, 0), (2, kind::HEARTBEAT, 0)],
        "retried on the next loop, oldest first"
    );
    host.state_mut().mavlink.tx_capacity = 0;
    assert!(deliver(&host, &enc(Message::Heartbeat, 3)));
    for now in (30..=250).step_by(10) {
        host.tick(now);
    }
    host.state_mut().mavlink.tx_capacity = 8192;
    host.tick(260);
    assert!(
        tunnel_acks(&host).is_empty(),
        "an ack the companion gave up on is not sent late"
    );
    let st = host.state();
    let warned = st.texts_with("NFFT: reply lost, TX buffer full");
    assert_eq!(warned.len(), 1);
    assert_eq!(warned[0].severity, 4);
    drop(st);
    host.tick(1000);
    let h = tunnel_replies(&host)
        .into_iter()
        .find_map(|m| {
            if let Message::Health(h) = m {
                Some(h)
            } else {
                None
            }
        })
        .expect("health report");
    assert_eq!(h.frames_good, 3, "the health layout is unchanged: {h:?}");
    let st = host.state();
    let report = st.texts_with("NFFT: TX full:");
    assert_eq!(report.len(), 1, "{:?}", st.gcs);
    assert_eq!(report[0].text, "NFFT: TX full: 3 replies deferred, 1 lost");
    assert_eq!(report[0].severity, 7);
    drop(st);
    assert_texts_fit(&host);
}

/// Real SITL, fresh boot, no companion on SERIAL2: the port's TX buffer fills with health
/// reports nobody reads, and the script used to warn "reply lost" about them (docs/sitl.md).
/// Unread replies on a port no companion has spoken on are dropped quietly; once one has, a
/// lost reply is reported as before.
#[test]
fn a_serial_port_nobody_reads_is_not_a_lost_reply_until_a_companion_speaks_on_it() {
    let mut host = octa_host(|_| {});
    host.set_serial_tx_capacity(0, 64);
    for now in (10..=30_000).step_by(10) {
        host.tick(now);
    }
    assert!(
        host.state().texts_with("reply lost").is_empty(),
        "{:?}",
        host.state().gcs
    );
    host.serial_push(0, &enc(Message::Heartbeat, 1)).unwrap();
    for now in (30_010..=60_000).step_by(10) {
        host.tick(now);
    }
    let st = host.state();
    let warned = st.texts_with("NFFT: reply lost, TX buffer full");
    assert_eq!(warned.len(), 1, "{:?}", st.gcs);
    drop(st);
    assert_texts_fit(&host);
}

/// On a fresh start the .parm's NFFT_*/NFFI_* lines are ignored (the parameters do not exist
/// when it is read), so the script's own defaults are what runs: both transports, injection
/// off. A vehicle without a scripting serial port then works over TUNNEL and says so once.
#[test]
fn fresh_start_runs_on_the_script_defaults_over_both_transports() {
    let mut host = ScriptHost::new().unwrap();
    host.load_parm_file(format!("{ROOT}/params/sitl-octa.parm"))
        .unwrap();
    // Lines a user might add to a defaults file, to no effect on a fresh start.
    let extra = std::env::temp_dir().join(format!("nfft-lua-mixer-{}.parm", std::process::id()));
    std::fs::write(&extra, "NFFT_TRANSPORT 0\nNFFI_ENABLE 1\n").unwrap();
    host.load_parm_file(&extra).unwrap();
    std::fs::remove_file(&extra).unwrap();
    host.load_file(format!("{ROOT}/lua/{INJECT}")).unwrap();
    host.load_file(format!("{ROOT}/lua/{MIXER}")).unwrap();
    for now in (0..=100).step_by(10) {
        host.tick(now);
    }
    assert!(host.errors().is_empty(), "{:?}", host.errors());
    let st = host.state();
    assert_eq!(st.param("NFFT_TRANSPORT"), Some(2.0));
    assert_eq!(st.param("NFFI_ENABLE"), Some(0.0), "safe by default");
    let said = st.texts_with("NFFT: no serial port 0, TUNNEL only");
    assert_eq!(said.len(), 1);
    assert_eq!(
        said[0].severity, 6,
        "INFO: not an error with NFFT_TRANSPORT 2"
    );
    assert!(st.gcs.iter().all(|t| t.severity > 3), "{:?}", st.gcs);
    drop(st);
    let ignored: Vec<String> = host.ignored_defaults().into_iter().map(|d| d.0).collect();
    assert_eq!(ignored, vec!["NFFI_ENABLE", "NFFT_TRANSPORT"]);
    let frame = heavy(&host, 1);
    assert!(deliver(&host, &frame));
    host.tick(110);
    assert_eq!(tunnel_acks(&host), vec![(1, kind::MIXER, 0)]);
    assert_texts_fit(&host);

    // With a scripting port as well, frames on either are applied and replies go out on both.
    let mut host = ScriptHost::new().unwrap();
    host.load_parm_file(format!("{ROOT}/params/sitl-octa.parm"))
        .unwrap();
    host.add_serial_port(0);
    host.load_file(format!("{ROOT}/lua/{MIXER}")).unwrap();
    host.tick(0);
    assert!(host.state().texts_with("no serial port").is_empty());
    assert!(deliver(&host, &enc(Message::Heartbeat, 1)));
    host.tick(10);
    host.serial_push(0, &heavy(&host, 2)).unwrap();
    host.tick(20);
    assert_eq!(
        acks(&host),
        vec![(1, kind::HEARTBEAT, 0), (2, kind::MIXER, 0)]
    );
    assert_eq!(
        tunnel_acks(&host),
        vec![(1, kind::HEARTBEAT, 0), (2, kind::MIXER, 0)]
    );
}

/// Without NFFT_TRANSPORT 2's fallback a missing port is an error, said once.
#[test]
fn serial_only_transport_without_a_port_is_an_error() {
    let mut host = ScriptHost::new().unwrap();
    host.load_parm_file(format!("{ROOT}/params/sitl-octa.parm"))
        .unwrap();
    host.set_param("NFFT_TRANSPORT", 0.0);
    host.load_file(format!("{ROOT}/lua/{MIXER}")).unwrap();
    host.tick(100);
    let st = host.state();
    let said = st.texts_with("NFFT: no serial port 0 (SERIALn_PROTOCOL 28)");
    assert_eq!(said.len(), 1);
    assert_eq!(said[0].severity, 3);
}
