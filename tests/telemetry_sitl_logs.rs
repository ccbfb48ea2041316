//! Telemetry decoding on real ArduCopter SITL flights (tests/data/sitl): the replay path
//! (tlog → TelemetryIngest) must give physically sensible samples on the vehicle's clock, map
//! ESC rpm to the right motor, and find no stale stream in a healthy log.

use nfft::link::tlog::Tlog;
use nfft::link::FrameDecoder;
use nfft::telemetry::{SampleData, Stream, StreamMonitor, TelemetryIngest, ALL_STREAMS};

fn log(name: &str) -> Tlog {
    Tlog::open(format!(
        "{}/tests/data/sitl/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

fn sidecar(name: &str) -> serde_json::Value {
    let path = format!("{}/tests/data/sitl/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn our_framing_accepts_every_frame_of_a_real_log() {
    let tlog = log("hover-m1-dead.tlog");
    let (records, stats) = tlog.decode_all();
    let mut decoder = FrameDecoder::new(None);
    let mut ours = 0u64;
    for rec in tlog.raw_records() {
        decoder.push(rec.frame);
        while decoder.next_frame().is_some() {
            ours += 1;
        }
    }
    let c = decoder.counters();
    assert_eq!(ours, records.len() as u64, "{c:?} vs {stats:?}");
    assert_eq!(c.crc_errors + c.unknown_messages, stats.undecodable);
    assert_eq!(c.garbage_bytes, 0);
}

#[test]
fn hover_log_decodes_to_sensible_samples_on_the_vehicle_clock() {
    let truth = sidecar("hover-m1-dead.json");
    let onset_us = truth["failures"][0]["onset_time_boot_ms"].as_u64().unwrap() * 1000;
    let cleared_us = truth["failures"][0]["cleared_time_boot_ms"]
        .as_u64()
        .unwrap()
        * 1000;
    let (records, _) = log("hover-m1-dead.tlog").decode_all();

    let mut ingest = TelemetryIngest::new(StreamMonitor::new(
        &ALL_STREAMS,
        records[0].time_us,
        500_000,
    ));
    let mut counts = [0u64; 6];
    let mut last_imu_us = 0;
    let mut first_imu_us = None;
    let mut hover_fz = Vec::new();
    let mut rpm_before = [0.0f64; 8];
    let mut rpm_during = [0.0f64; 8];
    let (mut n_before, mut n_during) = ([0u32; 8], [0u32; 8]);
    let mut worst_stale = Vec::new();
    let mut started = false;
    let mut esc_clock_error_us: i64 = 0;
    for rec in &records {
        if rec.header.system_id != 1 {
            continue;
        }
        let Some(s) = ingest.step(rec.time_us, &rec.message) else {
            continue;
        };
        // The healthy log never goes stale once every stream has begun (the logger asked for
        // them a while after it started recording).
        let problems: Vec<_> = ingest.monitor().problems(rec.time_us).collect();
        if !started && problems.is_empty() && s.time_boot_us > 1_000_000 {
            started = true;
            ingest.monitor_mut().restart(rec.time_us);
        }
        if started && worst_stale.len() < 5 {
            worst_stale.extend(
                problems
                    .iter()
                    .map(|p| format!("{} s: {p}", s.time_boot_us / 1_000_000)),
            );
        }
        let kind = match s.data {
            SampleData::Imu(imu) => {
                assert!(s.time_boot_us > last_imu_us, "IMU time went backwards");
                last_imu_us = s.time_boot_us;
                first_imu_us.get_or_insert(s.time_boot_us);
                // Level hover, before the failure: specific force is −g along body z.
                if (onset_us - 10_000_000..onset_us).contains(&s.time_boot_us) {
                    hover_fz.push(imu.specific_force_body_mps2.z);
                }
                0
            }
            SampleData::Attitude(a) => {
                assert!((a.attitude.quaternion().norm() - 1.0).abs() < 1e-9);
                1
            }
            SampleData::Position(p) => {
                if (onset_us - 10_000_000..onset_us).contains(&s.time_boot_us) {
                    // GUIDED hold at 10 m: NED z is about −10.
                    assert!((p.position_ned_m.z + 10.0).abs() < 1.5, "{p:?}");
                }
                2
            }
            SampleData::Servo(servo) => {
                if s.time_boot_us > 30_000_000 {
                    for pwm in &servo.pwm_us[..8] {
                        assert!((1000..=2000).contains(pwm), "{servo:?}");
                    }
                }
                3
            }
            SampleData::Esc(esc) => {
                // ESC_TELEMETRY carries no time: stamped from the latest timed message.
                esc_clock_error_us = esc_clock_error_us.max(
                    (s.time_boot_us as i64 - ingest.clock().latest_us().unwrap() as i64).abs(),
                );
                for k in 0..4 {
                    let motor = usize::from(esc.first_motor) + k;
                    if (onset_us - 5_000_000..onset_us).contains(&s.time_boot_us) {
                        rpm_before[motor] += esc.rpm[k];
                        n_before[motor] += 1;
                    }
                    // Well inside the failure window.
                    if (onset_us + 1_000_000..cleared_us - 1_000_000).contains(&s.time_boot_us) {
                        rpm_during[motor] += esc.rpm[k];
                        n_during[motor] += 1;
                    }
                }
                4
            }
            SampleData::Heartbeat(_) => 5,
        };
        counts[kind] += 1;
    }

    // Rates per second of the vehicle's clock (SITL ran slower than the logger's wall clock),
    // over the trimmed copy's own span.
    let duration_s = (last_imu_us - first_imu_us.unwrap()) as f64 / 1e6;
    let rates: Vec<f64> = counts.iter().map(|c| *c as f64 / duration_s).collect();
    println!("sample rates (IMU, attitude, position, servo, esc, heartbeat) = {rates:.1?}");
    // On the vehicle's clock the streams come at the requested intervals (5 ms; 20 ms for
    // position and ESC). Attitude counts twice (ATTITUDE and ATTITUDE_QUATERNION are both in
    // the log), and so does ESC (1_TO_4 and 5_TO_8).
    assert!((rates[0] - 200.0).abs() < 5.0);
    assert!((rates[1] - 400.0).abs() < 10.0);
    assert!((rates[2] - 50.0).abs() < 3.0);
    assert!((rates[3] - 200.0).abs() < 5.0);
    assert!((rates[4] - 100.0).abs() < 5.0);
    assert!(started, "the streams never all began");
    assert!(
        worst_stale.is_empty(),
        "stale in a healthy log: {worst_stale:?}"
    );
    assert!(
        esc_clock_error_us < 20_000,
        "ESC stamp off by {esc_clock_error_us} µs"
    );

    let fz = hover_fz.iter().sum::<f64>() / hover_fz.len() as f64;
    println!(
        "hover specific force z = {fz:.3} m/s² over {} samples",
        hover_fz.len()
    );
    assert!((fz + 9.81).abs() < 0.3);

    let before: Vec<f64> = (0..8)
        .map(|m| rpm_before[m] / f64::from(n_before[m]))
        .collect();
    let during: Vec<f64> = (0..8)
        .map(|m| rpm_during[m] / f64::from(n_during[m]))
        .collect();
    println!("mean rpm before {before:.0?}\nmean rpm during {during:.0?}");
    // SIM_VIB_MOT_MAX 250 gives about 8260 rpm at hover.
    for rpm in &before {
        assert!((6000.0..11000.0).contains(rpm), "{before:?}");
    }
    // Motor 1 (index 0 of ESC_TELEMETRY_1_TO_4) is the dead one; the others carry on.
    assert!(
        during[0] < 0.2 * before[0],
        "motor 1 rpm during failure {during:?}"
    );
    for m in 1..8 {
        assert!(during[m] > 0.5 * before[m], "motor {} {during:?}", m + 1);
    }
}

#[test]
fn a_stream_absent_from_a_log_is_named() {
    let (records, _) = log("fwd8-nominal.tlog").decode_all();
    let start = records[0].time_us;
    let mut ingest = TelemetryIngest::new(StreamMonitor::new(&ALL_STREAMS, start, 500_000));
    let mut end = start;
    for rec in records.iter().take(40_000) {
        if matches!(
            rec.message,
            mavlink::dialects::ardupilotmega::MavMessage::LOCAL_POSITION_NED(_)
        ) {
            continue;
        }
        ingest.step(rec.time_us, &rec.message);
        end = rec.time_us;
    }
    let problems: Vec<_> = ingest.monitor().problems(end).collect();
    assert_eq!(problems.len(), 1, "{problems:?}");
    assert_eq!(problems[0].stream, Stream::LocalPosition);
    let text = problems[0].to_string();
    assert!(text.starts_with("LOCAL_POSITION_NED: missing"), "{text}");
}
