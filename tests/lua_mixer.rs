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
    decode, tunnel, AckStatus, Health, Message, MixerUpdate, Uplink, UplinkConfig,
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
    host.tick(500); // 490 ms of silence: still inside NFFT_TIMEOUT = 0.5 s
    assert_ne!(host.state().motors.table().unwrap(), nominal);
    host.tick(520);
    let st = host.state();
    assert_eq!(st.motors.table().unwrap(), nominal);
    assert_eq!(
        st.accel_offset_ned_mss(),
        [0.0; 3],
        "feed-forward cleared explicitly, not left to the 3 s lapse"
    );
    let texts = st.texts_with("nominal mixer restored: no valid frame for 0.50 s");
    assert_eq!(texts.len(), 1);
    assert_eq!(texts[0].severity, 4);
    assert!(
        texts[0].time_ms > 500 && texts[0].time_ms <= 520,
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

fn deliver(host: &ScriptHost, frame: &[u8]) -> bool {
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    host.mavlink_deliver(0, header, &tunnel::wrap(frame, 1, 1).unwrap())
        .unwrap()
}

#[test]
fn tunnel_transport_applies_frames_and_acks_over_mavlink_in_both_struct_layouts() {
    for wide in [false, true] {
        let mut host = tunnel_host(wide);
        assert_eq!(host.state().mavlink.init, Some((1, 10)));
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
                    (255, 190),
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
    // mavlink:init(1, 10): a burst of 40 back-to-back messages loses everything past the queue.
    let mut host = tunnel_host(false);
    let mut queued = 0;
    for seq in 0..40u8 {
        queued += deliver(&host, &enc(Message::Heartbeat, seq)) as usize;
    }
    assert_eq!(queued, 10);
    assert_eq!(host.state().mavlink.dropped, 30);
    host.tick(10);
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
        system_id: 255,
        component_id: 190,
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
