//! What the pilot sees of nfft_mixer.lua (issue #19), in a real Lua 5.3 VM against the ArduPilot
//! API stand-in: the script's own texts when it applies a failure mixer, restores or reverts to
//! the nominal one, or refuses a mixer; η̂ and the mixer state as NAMED_VALUE_FLOAT; NFFT records
//! in the dataflash log. All of it comes from the autopilot's own component, so it reaches every
//! ground station whatever routes the companion's messages.

mod lua_support;
use lua_support::*;
use nfft::channel::frame::{encode_frame, MAX_FRAME};
use nfft::channel::message::kind;
use nfft::channel::{AckStatus, EtaReport, Message, MixerUpdate, Uplink, UplinkConfig};
use nfft::model::FactorTable;
use nfft::scripting::{GcsText, LogValue, ScriptHost};

fn enc(msg: Message, seq: u8) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = msg.encode(seq, &mut out).unwrap();
    out[..n].to_vec()
}

fn failure_table(host: &ScriptHost) -> FactorTable {
    let mut t = host.state().motors.table().unwrap();
    for (i, r) in t.rows_mut().iter_mut().enumerate() {
        r.throttle = (1.0 - 0.05 * i as f32).max(0.0);
    }
    t
}

fn eta_frame(eta: &[f64], seq: u8) -> Vec<u8> {
    enc(Message::Eta(EtaReport::new(eta).unwrap()), seq)
}

/// η̂ of an octa with motor 3 dead and motor 5 at 0.6.
const ETA_3_5: [f64; 8] = [1.0, 1.0, 0.0, 1.0, 0.6, 1.0, 1.0, 1.0];

fn nfft_texts(host: &ScriptHost) -> Vec<GcsText> {
    host.state()
        .gcs
        .iter()
        .filter(|t| t.text.starts_with("NFFT") && !t.text.starts_with("NFFT: mixer ready"))
        .cloned()
        .collect()
}

fn last_float(host: &ScriptHost, name: &str) -> f32 {
    host.state()
        .named_float_series(name)
        .last()
        .unwrap_or_else(|| panic!("no {name}"))
        .1
}

/// A failure mixer, then the η̂ it was built for one 20 ms uplink slot later (the bridge's
/// order): one CRITICAL text naming the motors below 1 and their η̂, on the loop the η̂ came in.
#[test]
fn failure_mixer_is_announced_critical_with_its_motors_and_their_eta() {
    let mut host = octa_host(|h| h.set_param("NFFT_GCS_HZ", 10.0));
    for now in (10..=500).step_by(10) {
        host.tick(now);
    }
    assert_eq!(last_float(&host, "NFST"), 0.0);
    assert_eq!(last_float(&host, "NFE3"), 1.0);
    let t = failure_table(&host);
    host.serial_push(0, &enc(Message::Mixer(MixerUpdate::full(&t, None)), 1))
        .unwrap();
    host.tick(510);
    host.serial_push(0, &eta_frame(&ETA_3_5, 2)).unwrap();
    host.tick(520);
    // Up to 900 ms: inside the 0.4 s watchdog after the last frame.
    for now in (530..=900).step_by(10) {
        host.tick(now);
    }
    assert_eq!(
        acks(&host)
            .iter()
            .map(|a| (a.0, a.1, a.2))
            .collect::<Vec<_>>(),
        vec![(1, kind::MIXER, 0), (2, kind::ETA, 0)]
    );
    let said = nfft_texts(&host);
    eprintln!("{said:?}");
    assert_eq!(said.len(), 1, "{said:?}");
    assert_eq!(said[0].text, "NFFT: failure mixer, M3 0.00 M5 0.60");
    assert_eq!(said[0].severity, 2);
    assert_eq!(said[0].time_ms, 520);
    assert_texts_fit(&host);

    // Graphs: NFE3 0 and NFE5 0.6 from the first publication after the η̂, the others 1.
    let st = host.state();
    let nfe3 = st.named_float_series("NFE3");
    let drop_at = nfe3.iter().find(|(_, v)| *v == 0.0).unwrap().0;
    eprintln!("NFE3 {:?}", &nfe3[nfe3.len() - 8..]);
    assert!((520..=620).contains(&drop_at), "NFE3 dropped at {drop_at}");
    assert!(nfe3
        .iter()
        .all(|(t, v)| (*t < drop_at && *v == 1.0) || (*t >= drop_at && *v == 0.0)));
    assert_eq!(last_float(&host, "NFE5"), 0.6);
    assert_eq!(last_float(&host, "NFE1"), 1.0);
    assert_eq!(last_float(&host, "NFST"), 1.0);
    assert!(st.named_float_series("NFE9").is_empty());
    // 10 Hz over 0..900 ms: 9 or 10 publications of each name.
    let n = st.named_float_series("NFST").len();
    assert!((9..=10).contains(&n), "{n} NFST in 0.9 s at 10 Hz");

    // The log: the mixer change (η̂ not yet known), then the η̂ it was built for.
    let log: Vec<_> = st.log_of("NFFT").cloned().collect();
    assert_eq!(log.len(), 2, "{log:?}");
    assert_eq!(log[0].labels, "St,Seq,E1,E2,E3,E4,E5,E6,E7,E8");
    assert_eq!(log[0].time_ms, 510);
    assert_eq!(log[0].float("St"), Some(1.0));
    assert_eq!(log[0].float("Seq"), Some(1.0));
    assert_eq!(log[0].float("E3"), Some(-1.0));
    assert_eq!(log[1].time_ms, 520);
    assert_eq!(log[1].float("E3"), Some(0.0));
    assert_eq!(log[1].float("E5"), Some(0.6f32 as f64));
    assert_eq!(log[1].get("E8"), Some(&LogValue::Float(1.0)));
}

/// A bridge that sends no η̂ (older than the ETA frame): the mixer is still announced, 100 ms
/// later, and says it does not know which motors.
#[test]
fn a_failure_mixer_without_eta_is_announced_after_100_ms() {
    let mut host = octa_host(|_| {});
    let t = failure_table(&host);
    host.serial_push(0, &enc(Message::Mixer(MixerUpdate::full(&t, None)), 1))
        .unwrap();
    for now in (10..=300).step_by(10) {
        host.tick(now);
    }
    let said = nfft_texts(&host);
    assert_eq!(said.len(), 1, "{said:?}");
    assert_eq!(said[0].text, "NFFT: failure mixer on, no estimate");
    assert_eq!((said[0].severity, said[0].time_ms), (2, 110));
}

/// η̂ that arrives first (a mixer re-sent after a revert: the bridge does not repeat an
/// unchanged η̂) is announced with the mixer; a second motor failing later is announced again,
/// and an unchanged η̂ or a dead motor recovering is not.
#[test]
fn eta_known_before_the_mixer_and_a_second_failure_are_each_announced_once() {
    let mut host = octa_host(|_| {});
    host.serial_push(0, &eta_frame(&ETA_3_5, 1)).unwrap();
    host.tick(10);
    assert!(
        nfft_texts(&host).is_empty(),
        "η̂ alone flies nothing and says nothing"
    );
    let t = failure_table(&host);
    host.serial_push(0, &enc(Message::Mixer(MixerUpdate::full(&t, None)), 2))
        .unwrap();
    host.tick(20);
    host.serial_push(0, &eta_frame(&ETA_3_5, 3)).unwrap();
    host.tick(30);
    let mut worse = ETA_3_5;
    worse[6] = 0.0;
    host.serial_push(0, &eta_frame(&worse, 4)).unwrap();
    host.tick(40);
    // Motor 7 coming back (0 → 0.03, as on SITL after SIM_ENGINE_FAIL clears) is no news;
    // dying again is.
    worse[6] = 0.03;
    host.serial_push(0, &eta_frame(&worse, 5)).unwrap();
    host.tick(50);
    worse[6] = 0.0;
    host.serial_push(0, &eta_frame(&worse, 6)).unwrap();
    host.tick(60);
    let said: Vec<_> = nfft_texts(&host)
        .into_iter()
        .map(|t| (t.time_ms, t.severity, t.text))
        .collect();
    assert_eq!(
        said,
        vec![
            (20, 2, "NFFT: failure mixer, M3 0.00 M5 0.60".to_string()),
            (
                40,
                2,
                "NFFT: failure mixer, M3 0.00 M5 0.60 M7 0.00".to_string()
            ),
            (
                60,
                2,
                "NFFT: failure mixer, M3 0.00 M5 0.60 M7 0.00".to_string()
            ),
        ]
    );
}

/// Four motors below 1 do not fit 50 characters: three are named, "+" says there are more.
#[test]
fn more_motors_than_a_statustext_holds_are_cut_with_a_plus() {
    let mut host = octa_host(|_| {});
    let t = failure_table(&host);
    host.serial_push(0, &enc(Message::Mixer(MixerUpdate::full(&t, None)), 1))
        .unwrap();
    host.serial_push(
        0,
        &eta_frame(&[0.0, 0.5, 0.25, 0.995, 1.0, 1.0, 1.0, 1.0], 2),
    )
    .unwrap();
    host.tick(10);
    let said = nfft_texts(&host);
    assert_eq!(
        said[0].text,
        "NFFT: failure mixer, M1 0.00 M2 0.50 M3 0.25 +"
    );
    assert_texts_fit(&host);
}

/// The watchdog's revert is a WARNING and leaves state 2; a revert the companion asks for is
/// INFO and state 0. Both are logged.
#[test]
fn revert_is_a_warning_and_restore_is_info_in_texts_graphs_and_log() {
    let mut host = octa_host(|h| h.set_param("NFFT_GCS_HZ", 10.0));
    let t = failure_table(&host);
    host.serial_push(0, &enc(Message::Mixer(MixerUpdate::full(&t, None)), 1))
        .unwrap();
    host.serial_push(0, &eta_frame(&ETA_3_5, 2)).unwrap();
    host.tick(10);
    for now in (20..=600).step_by(10) {
        host.tick(now);
    }
    let said = nfft_texts(&host);
    let revert = said.last().unwrap();
    assert_eq!(
        revert.text,
        "NFFT: nominal mixer restored: no valid frame 0.40s"
    );
    assert_eq!((revert.severity, revert.time_ms), (4, 420));
    assert_eq!(last_float(&host, "NFST"), 2.0);
    // The mixer flown is the nominal one, built for every motor at 1.
    assert_eq!(last_float(&host, "NFE3"), 1.0);

    // The companion again: its mixer, then its own revert.
    host.serial_push(0, &enc(Message::Mixer(MixerUpdate::full(&t, None)), 3))
        .unwrap();
    host.tick(610);
    host.tick(700);
    assert_eq!(last_float(&host, "NFST"), 1.0);
    assert_eq!(last_float(&host, "NFE3"), 0.0);
    let mut raw = [0u8; MAX_FRAME];
    let n = encode_frame(kind::REVERT, 4, &[], &mut raw).unwrap();
    host.serial_push(0, &raw[..n]).unwrap();
    host.tick(710);
    host.tick(800);
    let said = nfft_texts(&host);
    assert!(said
        .iter()
        .any(|t| t.time_ms == 610 && t.text == "NFFT: failure mixer, M3 0.00 M5 0.60"));
    let restore = said.last().unwrap();
    assert_eq!(
        restore.text,
        "NFFT: nominal mixer restored: companion request"
    );
    assert_eq!((restore.severity, restore.time_ms), (6, 710));
    assert_eq!(last_float(&host, "NFST"), 0.0);
    let st = host.state();
    let states: Vec<(u64, f64)> = st
        .log_of("NFFT")
        .map(|r| (r.time_ms, r.float("St").unwrap()))
        .collect();
    assert_eq!(
        states,
        vec![(10, 1.0), (10, 1.0), (420, 2.0), (610, 1.0), (710, 0.0)]
    );
}

fn refused_mixer(seq: u8) -> Vec<u8> {
    // A whole octa table whose throttle exponent nibble is 15: out of bounds (status 6).
    let mut p = vec![0x01, 0, 0xFF, 0, 0x0F, 0];
    p.extend([0u8; 48]);
    let mut raw = [0u8; MAX_FRAME];
    let n = encode_frame(kind::MIXER, seq, &p, &mut raw).unwrap();
    raw[..n].to_vec()
}

/// A mixer the script will not fly is a WARNING naming why, once per reason in 5 s; a patch
/// against the wrong base (the sender resends it whole at once) is not the pilot's concern.
#[test]
fn a_refused_mixer_is_a_warning_with_its_reason_once_per_reason_and_5_s() {
    let mut host = octa_host(|_| {});
    let mut seq = 1u8;
    for now in (10..=6000).step_by(10) {
        if now % 500 == 0 {
            host.serial_push(0, &refused_mixer(seq)).unwrap();
            seq += 1;
        }
        host.tick(now);
    }
    let t = failure_table(&host);
    let nominal = host.state().motors.table().unwrap();
    let patch = MixerUpdate::patch(200, &nominal, &t, None).unwrap();
    host.serial_push(0, &enc(Message::Mixer(patch), seq))
        .unwrap();
    host.tick(6010);
    let statuses: Vec<u8> = acks(&host).iter().map(|a| a.2).collect();
    assert_eq!(statuses.iter().filter(|&&s| s == 6).count(), 12);
    assert_eq!(*statuses.last().unwrap(), AckStatus::BaseMismatch as u8);
    let said: Vec<_> = nfft_texts(&host)
        .into_iter()
        .map(|t| (t.time_ms, t.severity, t.text))
        .collect();
    assert_eq!(
        said,
        vec![
            (500, 4, "NFFT: mixer 1 refused: out of bounds".to_string()),
            (5500, 4, "NFFT: mixer 11 refused: out of bounds".to_string()),
        ]
    );
    assert_eq!(host.state().motors.table().unwrap(), nominal);
}

/// The ETA frame is checked like any other: one byte per motor of this vehicle, each 0..200.
#[test]
fn eta_frames_of_the_wrong_motor_count_or_beyond_1_are_rejected() {
    let mut host = octa_host(|h| h.set_param("NFFT_GCS_HZ", 10.0));
    let t = failure_table(&host);
    host.serial_push(0, &enc(Message::Mixer(MixerUpdate::full(&t, None)), 1))
        .unwrap();
    host.serial_push(0, &eta_frame(&[0.0; 4], 2)).unwrap();
    let mut raw = [0u8; MAX_FRAME];
    let n = encode_frame(
        kind::ETA,
        3,
        &[201, 200, 200, 200, 200, 200, 200, 200],
        &mut raw,
    )
    .unwrap();
    host.serial_push(0, &raw[..n]).unwrap();
    let n = encode_frame(kind::ETA, 4, &[], &mut raw).unwrap();
    host.serial_push(0, &raw[..n]).unwrap();
    for now in (10..=200).step_by(10) {
        host.tick(now);
    }
    let statuses: Vec<(u8, u8)> = acks(&host).iter().map(|a| (a.0, a.2)).collect();
    assert_eq!(
        statuses,
        vec![
            (1, 0),
            (2, AckStatus::MotorCount as u8),
            (3, AckStatus::OutOfBounds as u8),
            (4, AckStatus::BadLength as u8)
        ]
    );
    assert_eq!(last_float(&host, "NFE1"), 1.0);
    assert_eq!(
        nfft_texts(&host)[0].text,
        "NFFT: failure mixer on, no estimate"
    );
    assert!(host.errors().is_empty());
}

/// NFFT_GCS_HZ is the rate; 0 sends no NAMED_VALUE_FLOAT at all.
#[test]
fn gcs_rate_parameter_sets_the_named_float_rate_and_0_turns_it_off() {
    let mut host = octa_host(|h| h.set_param("NFFT_GCS_HZ", 0.0));
    for now in (10..=3000).step_by(10) {
        host.tick(now);
    }
    assert!(host.state().named_floats.is_empty());
    let mut host = octa_host(|_| {});
    for now in (10..=10_000).step_by(10) {
        host.tick(now);
    }
    let st = host.state();
    // The default, 2 Hz: 20 of each over 10 s, eight motors and the state.
    for name in ["NFE1", "NFE8", "NFST"] {
        let n = st.named_float_series(name).len();
        assert!((20..=21).contains(&n), "{name}: {n} in 10 s");
    }
    assert_eq!(st.named_floats.len() % 9, 0);
}

/// The uplink sends η̂ after the mixer it belongs to, never before it, once per change; a
/// script that predates the ETA frame (acks `unknown type`) is sent no more of them.
#[test]
fn uplink_sends_eta_after_the_mixer_and_stops_for_a_script_that_does_not_know_it() {
    let mut host = octa_host(|_| {});
    let t = failure_table(&host);
    let mut up = Uplink::new(UplinkConfig::default());
    up.set_table(&t).unwrap();
    up.set_estimate(EtaReport::new(&ETA_3_5).unwrap());
    let mut sent = Vec::new();
    let mut now = 0;
    while now <= 300 {
        if let Some(f) = up.poll(now) {
            sent.push(f[2]);
            host.serial_push(0, f).unwrap();
        }
        host.tick(now);
        for m in replies(&host) {
            up.on_reply(now, &m);
        }
        now += 10;
    }
    assert_eq!(&sent[..2], &[kind::MIXER, kind::ETA]);
    assert_eq!(sent.iter().filter(|&&k| k == kind::ETA).count(), 1);
    assert_eq!(
        nfft_texts(&host)[0].text,
        "NFFT: failure mixer, M3 0.00 M5 0.60"
    );

    // An older script: every ETA frame is `unknown type`.
    let mut up = Uplink::new(UplinkConfig::default());
    up.set_estimate(EtaReport::new(&ETA_3_5).unwrap());
    let f = up.poll(0).unwrap().to_vec();
    assert_eq!(f[2], kind::ETA);
    up.on_reply(
        5,
        &Message::Ack {
            seq: f[3],
            kind: kind::ETA,
            status: AckStatus::UnknownType as u8,
        },
    );
    up.set_estimate(EtaReport::new(&[0.0; 8]).unwrap());
    for now in (20..=400).step_by(20) {
        if let Some(f) = up.poll(now) {
            assert_ne!(f[2], kind::ETA, "ETA sent again at {now} ms");
        }
    }
}
