//! The trimmed real-SITL flights in tests/data/sitl decode cleanly and hold what the sidecars say.

use mavlink::dialects::ardupilotmega::MavMessage;
use nfft::link::tlog::Tlog;

const LOGS: [&str; 4] = [
    "hover-m1-dead",
    "fwd5-m6-half",
    "fwd8-nominal",
    "square8-nominal",
];

fn sidecar(name: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(format!("tests/data/sitl/{name}.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn every_log_decodes_without_damage() {
    for name in LOGS {
        let log = Tlog::open(format!("tests/data/sitl/{name}.tlog")).unwrap();
        let (records, stats) = log.decode_all();
        assert_eq!(stats.undecodable, 0, "{name}: {stats:?}");
        assert_eq!(stats.resync_bytes, 0, "{name}: {stats:?}");
        let imu = records
            .iter()
            .filter(|r| matches!(r.message, MavMessage::HIGHRES_IMU(_)))
            .count();
        assert!(imu > 10_000, "{name}: only {imu} HIGHRES_IMU");
    }
}

#[test]
fn failure_acknowledgements_match_the_sidecars() {
    for name in LOGS {
        let truth = sidecar(name);
        let log = Tlog::open(format!("tests/data/sitl/{name}.tlog")).unwrap();
        let (records, _) = log.decode_all();
        // The sidecar's onset is the last ATTITUDE before the SIM_ENGINE_* acknowledgement that
        // starts or ends a failure (SIM_ENGINE_FAIL a non-zero servo mask with SIM_ENGINE_MUL < 1).
        let mut last_attitude_ms = 0u32;
        let (mut mask, mut mul) = (0.0f32, 1.0f32);
        let mut active = false;
        let mut acks = Vec::new();
        for r in &records {
            match &r.message {
                MavMessage::ATTITUDE(a) => last_attitude_ms = a.time_boot_ms,
                MavMessage::PARAM_VALUE(p) => {
                    match p.param_id.to_str().unwrap_or_default() {
                        "SIM_ENGINE_FAIL" => mask = p.param_value,
                        "SIM_ENGINE_MUL" => mul = p.param_value,
                        _ => continue,
                    }
                    let now_active = mask != 0.0 && mul < 1.0;
                    if now_active != active && last_attitude_ms > 0 {
                        acks.push(last_attitude_ms);
                    }
                    active = now_active;
                }
                _ => {}
            }
        }
        let failures = truth["failures"].as_array().unwrap();
        for f in failures {
            let onset = f["onset_time_boot_ms"].as_u64().unwrap() as u32;
            let cleared = f["cleared_time_boot_ms"].as_u64().unwrap() as u32;
            assert!(
                acks.contains(&onset),
                "{name}: onset {onset} not among {acks:?}"
            );
            assert!(
                acks.contains(&cleared),
                "{name}: clear {cleared} not among {acks:?}"
            );
        }
        if failures.is_empty() {
            assert!(
                acks.is_empty(),
                "{name}: nominal flight has SIM_ENGINE changes {acks:?}"
            );
        }
    }
}
