//! 10⁵ broken MAVLink frames into `nfft run` flying `nfft sim`, sent from the vehicle's own
//! address (a corrupt radio, or a forger on the vehicle's path: no source check can refuse
//! them), one per datagram, interleaved with the vehicle's real traffic. They are mutations of
//! frames captured from the vehicle in this very flight: bit flips, truncations, length fields
//! that lie, CRCs made with the wrong CRC_EXTRA, foreign system ids, MAVLink 1, NaN and
//! out-of-range telemetry with a good CRC, and plain random bytes.
//!
//! The bridge must not panic, must not change the mixer (no failure identified, no failure
//! mixer acked), and must count every one: the counters of its exit summary, class by class,
//! account for what was sent, and the vehicle's real frames all still arrive.

mod hostile_link_support;
mod ready_support;

use std::time::{Duration, Instant};

use hostile_link_support::{airborne_behind_relay, frame, summary_count};
use mavlink::dialects::ardupilotmega::*;
use mavlink::Message;
use nfft::link::FrameDecoder;
use ready_support::port;

const FRAMES: u64 = 100_000;
const RATE_PER_S: u64 = 4_000;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Class {
    BitFlip,
    Truncated,
    LengthLie,
    WrongCrcExtra,
    ForeignSystem,
    Mavlink1,
    BadValues,
    Random,
    /// A frame of the vehicle's from earlier in this flight, sent again as it was.
    Replayed,
}

const CLASSES: [Class; 9] = [
    Class::BitFlip,
    Class::Truncated,
    Class::LengthLie,
    Class::WrongCrcExtra,
    Class::ForeignSystem,
    Class::Mavlink1,
    Class::BadValues,
    Class::Random,
    Class::Replayed,
];

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        // xorshift64*
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// A captured frame, decoded, to mutate.
struct Seed {
    raw: Vec<u8>,
    message: MavMessage,
    component: u8,
}

/// The frame's CRC redone over its header and payload with `extra` (MAVLink 2, unsigned).
fn recrc(bytes: &mut [u8], extra: u8) {
    let n = bytes.len();
    let crc = mavlink::calculate_crc(&bytes[1..n - 2], extra);
    bytes[n - 2..].copy_from_slice(&crc.to_le_bytes());
}

/// Telemetry the bridge uses, from the vehicle, with a good CRC and values no vehicle sends.
fn bad_values(rng: &mut Rng) -> MavMessage {
    let bad = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1e30][rng.below(4)];
    match rng.below(4) {
        0 => MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: 1,
            roll: bad,
            ..ATTITUDE_DATA::DEFAULT
        }),
        1 => MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: 1,
            zacc: bad,
            ..HIGHRES_IMU_DATA::DEFAULT
        }),
        2 => MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: 1,
            yawspeed: 1e4,
            ..ATTITUDE_DATA::DEFAULT
        }),
        // Outside MOT_PWM_MIN/MAX (1000..2000 on the sim) by more than the margin.
        _ => MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
            time_usec: 1,
            servo1_raw: 1500,
            servo6_raw: 2600 + rng.below(60000) as u16 % 60000,
            ..SERVO_OUTPUT_RAW_DATA::DEFAULT
        }),
    }
}

/// Telemetry the estimator orders by vehicle time.
fn timed(m: &MavMessage) -> bool {
    matches!(
        m,
        MavMessage::ATTITUDE(_)
            | MavMessage::ATTITUDE_QUATERNION(_)
            | MavMessage::HIGHRES_IMU(_)
            | MavMessage::RAW_IMU(_)
            | MavMessage::SCALED_IMU(_)
            | MavMessage::LOCAL_POSITION_NED(_)
            | MavMessage::SERVO_OUTPUT_RAW(_)
    )
}

fn mutate(class: Class, seed: &Seed, rng: &mut Rng) -> Vec<u8> {
    let mut f = seed.raw.clone();
    let n = f.len();
    match class {
        Class::BitFlip => {
            // Past the start byte and the length (those are other classes), 1 to 3 distinct
            // bits: the same bit twice would give the frame back intact (that is `Replayed`).
            let mut bits: Vec<usize> = Vec::new();
            let flips = 1 + rng.below(3);
            while bits.len() < flips {
                let bit = 16 + rng.below((n - 2) * 8);
                if !bits.contains(&bit) {
                    bits.push(bit);
                }
            }
            for bit in bits {
                f[bit / 8] ^= 1 << (bit % 8);
            }
        }
        Class::Replayed => {}
        Class::Truncated => f.truncate(1 + rng.below(n - 1)),
        Class::LengthLie => {
            let len = f[1];
            f[1] = loop {
                let l = rng.next() as u8;
                if l != len {
                    break l;
                }
            };
        }
        Class::WrongCrcExtra => {
            let extra = MavMessage::extra_crc(seed.message.message_id());
            recrc(&mut f, extra ^ (1 + rng.below(255) as u8));
        }
        Class::ForeignSystem => {
            f = frame(2 + rng.below(253) as u8, seed.component, &seed.message);
        }
        Class::Mavlink1 => {
            let mut wire = Vec::new();
            let header = mavlink::MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 0,
            };
            // MAVLink 1 has 8-bit message ids: the others go as a HEARTBEAT.
            let message = if seed.message.message_id() <= 255 {
                seed.message.clone()
            } else {
                MavMessage::HEARTBEAT(HEARTBEAT_DATA::DEFAULT)
            };
            mavlink::write_versioned_msg(&mut wire, mavlink::MavlinkVersion::V1, header, &message)
                .unwrap();
            f = wire;
        }
        Class::BadValues => f = frame(1, 1, &bad_values(rng)),
        Class::Random => {
            // Random bytes with no start byte: pure garbage, counted byte by byte.
            f = (0..1 + rng.below(280))
                .map(|_| match rng.next() as u8 {
                    0xFD | 0xFE => 0x00,
                    b => b,
                })
                .collect();
        }
    }
    f
}

#[test]
fn a_hundred_thousand_broken_frames_change_nothing_and_are_all_counted() {
    let (_sim, relay, mut run, _gcs) = airborne_behind_relay(port(3));

    relay
        .capture
        .store(true, std::sync::atomic::Ordering::Relaxed);
    std::thread::sleep(Duration::from_secs(1));
    relay
        .capture
        .store(false, std::sync::atomic::Ordering::Relaxed);
    let mut seeds = Vec::new();
    let mut splitter = FrameDecoder::new(None);
    for d in relay.captured.lock().unwrap().iter() {
        splitter.push(d);
        while let Some(f) = splitter.next_frame() {
            // Unsigned MAVLink 2 only (what the sim sends).
            if f.raw_bytes()[2] == 0 {
                seeds.push(Seed {
                    raw: f.raw_bytes().to_vec(),
                    message: f.message,
                    component: f.header.component_id,
                });
            }
        }
    }
    assert!(seeds.len() > 200, "only {} frames captured", seeds.len());
    let kinds: std::collections::BTreeSet<u32> =
        seeds.iter().map(|s| s.message.message_id()).collect();
    println!("{} seed frames of {} message ids", seeds.len(), kinds.len());

    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut sent = [0u64; CLASSES.len()];
    let mut random_bytes = 0u64;
    // Replayed frames that carry a vehicle time (the others cannot be told from live ones).
    let mut replayed_timed = 0u64;
    let t0 = Instant::now();
    for i in 0..FRAMES {
        let class = CLASSES[i as usize % CLASSES.len()];
        let seed = &seeds[rng.below(seeds.len())];
        let bytes = mutate(class, seed, &mut rng);
        assert!(relay.send_as_vehicle(&bytes));
        sent[i as usize % CLASSES.len()] += 1;
        if class == Class::Random {
            random_bytes += bytes.len() as u64;
        }
        if class == Class::Replayed && timed(&seed.message) {
            replayed_timed += 1;
        }
        let due = t0 + Duration::from_micros(i * 1_000_000 / RATE_PER_S);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    let fuzz_s = t0.elapsed().as_secs_f64();
    // Give a failure mixer (none is expected) time to be acked; then hold the vehicle's
    // traffic so that what the relay passed and what the bridge counted are compared at rest
    // (the bridge publishes its counters every 100 ms).
    std::thread::sleep(Duration::from_secs(3));
    relay.hold.store(true, std::sync::atomic::Ordering::Relaxed);
    std::thread::sleep(Duration::from_millis(600));
    assert!(run.running(), "nfft run died:\n{}", run.output());
    let status = run.interrupt().expect("nfft run did not stop");
    let genuine = relay
        .frames_to_bridge
        .load(std::sync::atomic::Ordering::Relaxed);
    let out = run.output();
    let summary = out
        .lines()
        .rev()
        .find(|l| l.contains("nfft run: link"))
        .unwrap_or_else(|| panic!("no link summary:\n{out}"))
        .to_string();
    println!(
        "{FRAMES} frames in {fuzz_s:.1} s, by class {:?}",
        CLASSES.iter().zip(sent).collect::<Vec<_>>()
    );
    println!("{summary}");
    let said: Vec<&str> = out.lines().filter(|l| !l.contains(" η̂ [")).collect();
    println!(
        "nfft run said (status lines left out):\n{}",
        said.join("\n")
    );
    assert!(status.success(), "exit {status}:\n{out}");
    assert!(!out.contains("panicked"), "{out}");
    assert!(
        !out.contains("Identified"),
        "a failure was identified:\n{out}"
    );
    assert!(!out.contains("acked the failure mixer"), "{out}");
    // Replayed frames are not a reboot: the session (and any failure mixer) goes on.
    assert!(!out.contains("the vehicle rebooted"), "{out}");
    assert_eq!(
        out.matches("ready").count(),
        1,
        "the bridge restarted:\n{out}"
    );

    let count = |what: &str| summary_count(&out, what).unwrap_or(0);
    let of = |c: Class| sent[CLASSES.iter().position(|k| *k == c).unwrap()];
    let (ok, crc, foreign, bad, v1, garbage, unknown, lagged) = (
        count("frames ok"),
        count("bad CRC"),
        count("from other systems"),
        count("telemetry messages out of range or NaN dropped"),
        count("MAVLink 1 frames"),
        count("garbage bytes"),
        count("unknown message ids"),
        count("frames telemetry fell behind on"),
    );
    let stale = count("samples behind the vehicle's clock dropped");
    let broken =
        of(Class::BitFlip) + of(Class::WrongCrcExtra) + of(Class::Truncated) + of(Class::LengthLie);
    // A flipped flags byte is refused before the CRC is looked at.
    let refused = crc
        + count("with unknown flags")
        + count("signed while signing is off")
        + unknown
        + count("undecodable payloads");
    let genuine_ok = ok.saturating_sub(of(Class::BadValues) + of(Class::Replayed));
    let lost = genuine.saturating_sub(genuine_ok);
    println!(
        "good-CRC classes counted: foreign {foreign}/{}, MAVLink 1 {v1}/{}, bad values {bad} (+ {lagged} frames telemetry fell behind on)/{}; \
         broken {broken}: {refused} refused ({crc} bad CRC); random bytes {random_bytes}, garbage bytes {garbage}; \
         replayed {} ({replayed_timed} timed): {stale} stale samples dropped; \
         genuine frames {genuine} relayed, {genuine_ok} decoded ({lost} lost or swallowed)",
        of(Class::ForeignSystem),
        of(Class::Mavlink1),
        of(Class::BadValues),
        of(Class::Replayed)
    );
    // Frames with a good CRC are counted one each. The few missing were swallowed by a false
    // start byte that named an unknown message id of our system and ended on a start byte (so
    // its length was trusted: counted under "unknown message ids").
    let within =
        |counted: u64, sent: u64| counted <= sent && sent - counted <= sent / 500 + unknown;
    assert!(within(foreign, of(Class::ForeignSystem)), "{summary}");
    assert!(within(v1, of(Class::Mavlink1)), "{summary}");
    // The sim's own telemetry is never out of range: all of these are ours, bar those the
    // telemetry task missed when it fell behind (it was not checked, and not used either),
    // and bar a broken frame that passes MAVLink's 16-bit CRC by chance, as one in 65536 does
    // (the limit of the protocol, not of the parser): its misread payload is then refused here.
    // CI saw one once in 44445 broken frames: 11112 refused of 11111 sent, and one frame more
    // decoded than genuine ones relayed.
    let by_chance = 3 + 4 * broken / 65_536;
    assert!(bad <= of(Class::BadValues) + by_chance, "{summary}");
    assert!(
        within(
            (bad + lagged).min(of(Class::BadValues)),
            of(Class::BadValues)
        ),
        "{summary}"
    );
    // Every frame with a broken CRC is refused at least once (a corrupted frame can hold a
    // start byte that fails once more); a truncated one or one whose length lies fails once the
    // bytes behind it arrive.
    assert!(
        refused >= broken,
        "{refused} frames refused for {broken} broken: {summary}"
    );
    assert!(crc as f64 >= 0.9 * broken as f64, "{summary}");
    assert!(garbage >= random_bytes, "{summary}");
    // A replayed timed sample more than a second old is dropped before the estimator; those in
    // the fuzz's first second (the seeds are from the second before it) are not old yet.
    assert!(stale <= replayed_timed, "{summary}");
    assert!(
        stale + lagged >= replayed_timed * 9 / 10,
        "{stale} stale of {replayed_timed}: {summary}"
    );
    // The vehicle's real frames all still arrive, bar those swallowed as above.
    assert!(
        (lost as f64) <= 0.002 * genuine as f64 + unknown as f64,
        "{lost} of {genuine} genuine frames lost: {summary}"
    );
    assert!(fuzz_s < 60.0, "the fuzz took {fuzz_s:.1} s");
}
