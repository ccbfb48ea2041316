//! The Rust side of the channel on its own: frames, packing, stream resync, the sender's
//! pacing, retries and patches, and the byte budget docs/channel.md quotes.

use nfft::channel::frame::{encode_frame, parse_frame, MAX_FRAME, MAX_PAYLOAD};
use nfft::channel::message::kind;
use nfft::channel::{
    decode, AckStatus, ChannelError, Deframer, Message, MixerUpdate, Uplink, UplinkConfig,
};
use nfft::model::{FactorTable, MotorFactors};
use proptest::prelude::*;

fn table(n: usize, seed: f32) -> FactorTable {
    let rows: Vec<MotorFactors> = (0..n)
        .map(|i| {
            let x = seed + i as f32;
            MotorFactors {
                throttle: 0.5 + 0.4 * x.sin().abs(),
                roll: 0.5 * x.cos(),
                pitch: -0.45 * (1.3 * x).sin(),
                yaw: if i % 2 == 0 { 0.5 } else { -0.5 },
            }
        })
        .collect();
    FactorTable::new(&rows).unwrap()
}

fn enc(msg: Message, seq: u8) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = msg.encode(seq, &mut out).unwrap();
    out[..n].to_vec()
}

#[test]
fn byte_budget_full_octa_table_with_feedforward_fits_a_third_of_115200_baud_at_50_hz() {
    let frame = enc(
        Message::Mixer(MixerUpdate::full(&table(8, 0.3), Some([0.1, 0.2, 0.3]))),
        0,
    );
    assert_eq!(frame.len(), 75);
    let bytes_per_s = 50.0 * frame.len() as f64;
    let link_bytes_per_s = 115_200.0 / 10.0; // 8N1: ten bits per byte
    let share = bytes_per_s / link_bytes_per_s;
    eprintln!("full 8-motor table + feed-forward: {} bytes, {bytes_per_s} B/s at 50 Hz, {:.1} % of 115200 baud", frame.len(), 100.0 * share);
    assert!(share < 1.0 / 3.0, "{share}");
    // A 12-motor table still fits one TUNNEL payload.
    assert!(
        enc(
            Message::Mixer(MixerUpdate::full(&table(12, 0.3), Some([0.0; 3]))),
            0
        )
        .len()
            <= 128
    );
}

#[test]
fn packing_error_is_within_half_a_step_of_each_column() {
    for seed in [0.0f32, 0.7, 2.1] {
        for n in [4, 6, 8, 12] {
            let mut t = table(n, seed);
            t.rows_mut()[0].throttle = 1.0; // common value: must keep the fine step
            let Message::Mixer(m) = decode(&enc(Message::Mixer(MixerUpdate::full(&t, None)), 1))
                .unwrap()
                .1
            else {
                panic!()
            };
            let got = m.apply_to(&t);
            for (a, b) in got.rows().iter().zip(t.rows()) {
                // Throttle below 2 and the others below 1 use the 2^-11 step.
                assert!((a.throttle - b.throttle).abs() <= 2.45e-4, "{a:?} {b:?}");
                assert!(
                    (a.roll - b.roll).abs() <= 2.45e-4
                        && (a.pitch - b.pitch).abs() <= 2.45e-4
                        && (a.yaw - b.yaw).abs() <= 2.45e-4
                );
            }
        }
    }
}

#[test]
fn encoder_refuses_what_the_flight_controller_would_reject() {
    let mut out = [0u8; MAX_FRAME];
    let mut t = table(8, 0.1);
    t.rows_mut()[2].roll = f32::NAN;
    assert!(matches!(
        Message::Mixer(MixerUpdate::full(&t, None)).encode(0, &mut out),
        Err(ChannelError::NotFinite { .. })
    ));
    let mut t = table(8, 0.1);
    t.rows_mut()[4].yaw = 4.5;
    assert_eq!(
        Message::Mixer(MixerUpdate::full(&t, None)).encode(0, &mut out),
        Err(ChannelError::FactorOutOfRange {
            motor: 5,
            value: 4.5
        })
    );
    let mut t = table(8, 0.1);
    t.rows_mut()[0].throttle = -0.1;
    assert!(Message::Mixer(MixerUpdate::full(&t, None))
        .encode(0, &mut out)
        .is_err());
    assert!(Message::FeedForward {
        accel_ned_mss: [0.0, f32::INFINITY, 0.0]
    }
    .encode(0, &mut out)
    .is_err());
    assert!(encode_frame(kind::HEARTBEAT, 0, &[0; MAX_PAYLOAD + 1], &mut out).is_err());
    let mut up = Uplink::new(UplinkConfig::default());
    assert!(up.set_feedforward([f32::NAN, 0.0, 0.0]).is_err());
    let mut t = table(8, 0.1);
    t.rows_mut()[1].pitch = f32::NAN;
    assert!(up.set_table(&t).is_err());
    assert!(
        up.poll(0)
            .is_some_and(|f| decode(f).unwrap().1 == Message::Heartbeat),
        "nothing refused was queued"
    );
}

#[test]
fn decoder_names_what_is_wrong() {
    let good = enc(
        Message::FeedForward {
            accel_ned_mss: [1.0, 2.0, 3.0],
        },
        5,
    );
    assert_eq!(
        decode(&good).unwrap(),
        (
            5,
            Message::FeedForward {
                accel_ned_mss: [1.0, 2.0, 3.0]
            }
        )
    );
    let mut bad = good.clone();
    bad[7] ^= 1;
    assert!(matches!(decode(&bad), Err(ChannelError::BadCrc { .. })));
    assert!(matches!(
        decode(&good[..good.len() - 1]),
        Err(ChannelError::Truncated { .. })
    ));
    let mut big = good.clone();
    big[4] = 200;
    assert!(matches!(
        parse_frame(&big),
        Err(ChannelError::Oversized { max: 119, got: 200 })
    ));
    let mut out = [0u8; MAX_FRAME];
    let n = encode_frame(0x40, 1, &[], &mut out).unwrap();
    assert_eq!(
        decode(&out[..n]),
        Err(ChannelError::UnknownType { kind: 0x40 })
    );
    let n = encode_frame(kind::ACK, 1, &[1, 2], &mut out).unwrap();
    assert_eq!(
        decode(&out[..n]),
        Err(ChannelError::BadLength {
            kind: kind::ACK,
            got: 2
        })
    );
    assert!(ChannelError::BadLength {
        kind: kind::ACK,
        got: 2
    }
    .to_string()
    .contains("2-byte payload"));
}

#[test]
fn deframer_resynchronises_after_garbage_false_starts_and_bad_crcs() {
    let a = enc(Message::Heartbeat, 1);
    let b = enc(
        Message::FeedForward {
            accel_ned_mss: [0.5; 3],
        },
        2,
    );
    let c = enc(
        Message::Ack {
            seq: 9,
            kind: 1,
            status: 0,
        },
        0,
    );
    let mut stream = vec![0x00, 0xFA, 0xFA, 0x01, 0x02, 0x77]; // garbage with a false start claiming 119 bytes
    stream.extend_from_slice(&a);
    let mut corrupt = b.clone();
    corrupt[9] ^= 0xFF;
    stream.extend_from_slice(&corrupt);
    stream.extend_from_slice(&b);
    stream.extend_from_slice(&[0xFA, 0x01, 0x01, 0x00, 0xF0]); // impossible length
    stream.extend_from_slice(&c);
    // The false start swallows `a`, `b` and `c` while it waits for 128 bytes; a rescan must find them.
    stream.extend_from_slice(&[0u8; 128]);
    let mut got = Vec::new();
    let mut d = Deframer::default();
    for chunk in stream.chunks(7) {
        d.push(chunk, |f| got.push(nfft::channel::decode_raw(&f).unwrap()));
    }
    assert_eq!(
        got,
        vec![
            (1, Message::Heartbeat),
            (
                2,
                Message::FeedForward {
                    accel_ned_mss: [0.5; 3]
                }
            ),
            (
                0,
                Message::Ack {
                    seq: 9,
                    kind: 1,
                    status: 0
                }
            )
        ]
    );
    assert!(
        d.stats().bad_crc >= 1 && d.stats().oversized >= 1,
        "{:?}",
        d.stats()
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn any_bytes_decode_to_an_error_or_a_frame_never_a_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        let _ = decode(&bytes);
        let mut d = Deframer::default();
        d.push(&bytes, |f| { let _ = nfft::channel::decode_raw(&f); });
    }

    #[test]
    fn mixer_round_trips_through_the_packing(seed in -10.0f32..10.0, n in 1usize..=12, ff in proptest::option::of([-5.0f32..5.0, -5.0f32..5.0, -5.0f32..5.0]), mask_bits in 1u16..4096) {
        let t = table(n, seed);
        let full = MixerUpdate::full(&t, ff);
        let (seq, msg) = decode(&enc(Message::Mixer(full), 42)).unwrap();
        prop_assert_eq!(seq, 42);
        let Message::Mixer(m) = msg else { panic!() };
        prop_assert_eq!(m.mask, full.mask);
        prop_assert_eq!(m.accel_ned_mss, ff);
        // Decoding what was decoded changes nothing: the packing is exact on its own grid.
        let again = nfft::channel::uplink::as_received(&m);
        prop_assert_eq!(again, m);
        // Patches carry exactly the masked rows.
        let mask = mask_bits & ((1u32 << n) - 1) as u16;
        if mask != 0 {
            let mut p = full;
            p.full = false;
            p.mask = mask;
            let Message::Mixer(pm) = decode(&enc(Message::Mixer(p), 1)).unwrap().1 else { panic!() };
            prop_assert_eq!(pm.row_count(), mask.count_ones() as usize);
        }
    }
}

/// A flight controller that applies everything and acks at once.
fn ack_for(frame: &[u8]) -> Message {
    let f = parse_frame(frame).unwrap();
    Message::Ack {
        seq: f.seq,
        kind: f.kind,
        status: AckStatus::Applied as u8,
    }
}

#[test]
fn sender_paces_frames_and_keeps_the_window_bounded() {
    let cfg = UplinkConfig {
        pace_ms: 20,
        max_in_flight: 3,
        heartbeat_ms: 20,
        ack_timeout_ms: 150,
        ..UplinkConfig::default()
    };
    let mut up = Uplink::new(cfg);
    up.set_table(&table(8, 0.0)).unwrap();
    up.set_feedforward([0.0, 0.0, 1.0]).unwrap();
    let mut times = Vec::new();
    for now in 0..200u64 {
        if up.poll(now).is_some() {
            times.push(now);
        }
    }
    // Nothing is acked: one frame per 20 ms until three are in flight, then nothing until the
    // oldest times out at 150 ms.
    assert_eq!(times, vec![0, 20, 40, 150, 170, 190]);
    assert_eq!(up.stats().ack_timeouts, 3);
}

#[test]
fn sender_retries_an_unacked_table_and_then_sends_patches_against_the_acked_one() {
    let cfg = UplinkConfig::default();
    let mut up = Uplink::new(cfg);
    let t1 = table(8, 0.0);
    up.set_table(&t1).unwrap();
    let first = up.poll(0).unwrap().to_vec();
    assert!(matches!(decode(&first).unwrap().1, Message::Mixer(m) if m.full));
    // Lost: no ack. After the ack timeout the table goes again, with a new sequence number.
    let mut resent = None;
    for now in (20..=cfg.ack_timeout_ms + 40).step_by(20) {
        if let Some(f) = up.poll(now) {
            if let Message::Mixer(_) = decode(f).unwrap().1 {
                resent = Some((now, f.to_vec()));
                break;
            }
        }
    }
    let (t_resend, resent) = resent.expect("the table was retried");
    assert!(t_resend >= cfg.ack_timeout_ms);
    assert_ne!(
        parse_frame(&resent).unwrap().seq,
        parse_frame(&first).unwrap().seq
    );
    assert_eq!(up.stats().ack_timeouts, 1);
    up.on_reply(t_resend + 5, &ack_for(&resent));
    assert_eq!(
        up.applied_table(),
        Some(&nfft::channel::uplink::quantised(&t1))
    );
    // One row changes: a patch naming the acked frame as its base.
    let mut t2 = t1;
    t2.rows_mut()[5].throttle = 0.0;
    up.set_table(&t2).unwrap();
    let patch = up.poll(t_resend + 40).unwrap().to_vec();
    let Message::Mixer(m) = decode(&patch).unwrap().1 else {
        panic!()
    };
    assert!(!m.full);
    assert_eq!(m.mask, 1 << 5);
    assert_eq!(m.base_seq, parse_frame(&resent).unwrap().seq);
    // The script says the base is gone: the next attempt is a whole table.
    let f = parse_frame(&patch).unwrap();
    up.on_reply(
        t_resend + 45,
        &Message::Ack {
            seq: f.seq,
            kind: f.kind,
            status: AckStatus::BaseMismatch as u8,
        },
    );
    assert_eq!(
        up.stats().last_reject,
        Some((kind::MIXER, AckStatus::BaseMismatch))
    );
    let again = up.poll(t_resend + 80).unwrap().to_vec();
    assert!(matches!(decode(&again).unwrap().1, Message::Mixer(m) if m.full));
}

#[test]
fn sender_keeps_the_watchdog_fed_and_refreshes_feedforward() {
    let mut up = Uplink::new(UplinkConfig::default());
    up.set_feedforward([0.0, 0.5, 0.0]).unwrap();
    let mut kinds = Vec::new();
    for now in (0..1000u64).step_by(10) {
        if let Some(f) = up.poll(now) {
            let a = ack_for(f);
            kinds.push((now, decode(f).unwrap().1.kind()));
            up.on_reply(now + 2, &a);
        }
    }
    let ff: Vec<_> = kinds
        .iter()
        .filter(|k| k.1 == kind::FEEDFORWARD)
        .map(|k| k.0)
        .collect();
    assert_eq!(ff, vec![0, 200, 400, 600, 800]);
    // Never more than heartbeat_ms between frames, so a 500 ms watchdog never fires.
    let gaps = kinds.windows(2).map(|w| w[1].0 - w[0].0).max().unwrap();
    assert!(gaps <= 100, "{gaps}");
    assert!(up.link_up(1000));
    assert!(!up.link_up(3000));
}

#[test]
fn commands_are_retried_until_acked_and_their_outcome_reported() {
    let mut up = Uplink::new(UplinkConfig {
        ack_timeout_ms: 50,
        command_attempts: 3,
        ..UplinkConfig::default()
    });
    up.inject(3, 0.0, 500).unwrap();
    let mut injects = 0;
    for now in (0..400u64).step_by(10) {
        if let Some(f) = up.poll(now) {
            if decode(f).unwrap().1.kind() == kind::INJECT {
                injects += 1;
            }
        }
    }
    assert_eq!(injects, 3);
    assert_eq!(up.stats().commands_failed, 1);
    up.inject(3, 0.0, 500).unwrap();
    let f = up.poll(1000).unwrap();
    let p = parse_frame(f).unwrap();
    let (seq, k) = (p.seq, p.kind);
    up.on_reply(
        1005,
        &Message::Ack {
            seq,
            kind: k,
            status: AckStatus::Disabled as u8,
        },
    );
    assert_eq!(
        up.stats().last_command_result,
        Some((kind::INJECT, AckStatus::Disabled))
    );
}

#[test]
fn sender_refuses_feedforward_beyond_the_scripts_limit_and_tracks_nominal() {
    let mut up = Uplink::new(UplinkConfig::default());
    assert_eq!(
        up.set_feedforward([0.0, -5.5, 0.0]),
        Err(ChannelError::AccelOutOfRange {
            value: -5.5,
            max: 5.0
        })
    );
    assert!(up.set_feedforward([0.0, -5.0, 0.0]).is_ok());
    assert!(!up.vehicle_on_nominal());
    up.set_table(&table(8, 0.2)).unwrap();
    let f = up.poll(0).unwrap().to_vec();
    up.on_reply(5, &ack_for(&f));
    assert!(up.applied_table().is_some() && !up.vehicle_on_nominal());
    up.revert();
    let f = up.poll(40).unwrap().to_vec();
    assert_eq!(decode(&f).unwrap().1, Message::Revert);
    up.on_reply(45, &ack_for(&f));
    assert!(up.vehicle_on_nominal());
    assert_eq!(
        up.stats().last_command_result,
        Some((kind::REVERT, AckStatus::Applied))
    );
}
