//! Issue 18 on real ArduCopter SITL: `nfft run` started at the same moment as SITL, as a
//! companion powered with its flight controller. Nothing listens yet, then the scripts have
//! not run yet: the bridge waits through both, gets the mixer script's first channel ack, and
//! then handles a motor failure in hover as in the other SITL tests (identified within 0.3 s,
//! failure mixer acked within 0.4 s, on the vehicle's clock). Measured and printed: the time
//! from the cold start to the first channel ack, in vehicle time and in wall time.

mod sitl_support;

use std::time::{Duration, Instant};

use sitl_support::bridge::Bridge;
use sitl_support::channel_log::ChannelLog;
use sitl_support::flight::{fly_failure_program, Regime, ALTITUDE_M};
use sitl_support::gcs::{Gcs, AUTOPILOT, COMPANION};
use sitl_support::report::{bridge_response, ms};
use sitl_support::sitl::{locate, Sitl};

const MOTOR: u8 = 6;
const READY: &str = "ready: the mixer script acked the channel";

#[test]
fn bridge_started_with_sitl_waits_for_it_then_handles_a_failure() {
    let label = "cold-start";
    let Some(bin) = locate(label) else {
        return;
    };
    let cold = Instant::now();
    let sitl = Sitl::start(&bin, label);
    let mut bridge = Bridge::start(&sitl, "bridge");
    // The ground station comes second: SITL waits for SERIAL0 before it runs, so the bridge
    // on SERIAL1 was there first whatever the order of the two connects.
    let gcs = Gcs::connect(sitl.gcs_port(), sitl.speedup, label);
    gcs.record_truth();
    let up_ms = gcs.wait_for(60.0, "\"NFFT: bridge up\" (the first channel ack)", |t| {
        !t.texts_from(COMPANION, "NFFT: bridge up", 0).is_empty()
    });
    let until = Instant::now() + Duration::from_secs(10);
    while !bridge.output().contains(READY) && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    let ready_wall_s = cold.elapsed().as_secs_f64();
    let out = bridge.output();
    assert!(bridge.running(), "nfft run exited:\n{out}");
    let ready_line = out
        .lines()
        .find(|l| l.contains(READY))
        .unwrap_or_else(|| panic!("no `{READY}`:\n{out}"))
        .to_string();
    // It waited: for the vehicle to listen or talk, and said so once.
    assert_eq!(out.matches("waiting for the HEARTBEAT").count(), 1, "{out}");
    assert!(
        out.matches("waiting for the scripts' parameters").count() <= 1,
        "{out}"
    );
    assert!(!out.contains('\r'), "{out:?}");
    let script_ready_ms = gcs
        .truth()
        .texts_from(AUTOPILOT, "NFFT: mixer ready", 0)
        .first()
        .map(|t| t.after_ms);
    // The bridge's own figures: wall time since it started and vehicle time at the ack.
    let (bridge_wall_s, ack_vehicle_s) = parse_ready(&ready_line);

    let hold = {
        // Connected this early, GUIDED can be set before ArduCopter reads its RC inputs for
        // the first time; the mode switch then puts it back in STABILIZE (mode 0), it arms
        // there and disarms 10 s later (CI, Dec 24: "take-off refused, armed false, mode 0").
        // With the EKF on GPS the RC inputs have long been read.
        gcs.wait_gps(120.0);
        gcs.guided();
        gcs.arm_when_ready(120.0);
        gcs.takeoff(ALTITUDE_M)
    };
    let records = fly_failure_program(&gcs, hold, &[(MOTOR, Regime::Hover)], 4.0, 5.0);
    gcs.save(&sitl.dir);
    std::thread::sleep(Duration::from_millis(300));
    let log = ChannelLog::read(&bridge.tlog, 8);
    let first_ack_ms = log.acks.iter().find(|a| a.status == 0).map(|a| a.t_ms);
    let r = bridge_response(&gcs, &bridge, &log, &records[0]);
    assert!(gcs.truth().armed, "disarmed during the failure");
    assert!(bridge.running(), "nfft run exited:\n{}", bridge.output());
    eprintln!(
        "cold start: bridge started with SITL; scripts ready at vehicle {} s; first channel ack at vehicle {} s (bridge: {}; \"NFFT: bridge up\" at the GCS {:.3} s); wall {:.1} s after SITL's start (bridge: {})",
        ms(script_ready_ms),
        ms(first_ack_ms.filter(|t| *t > 0)),
        ack_vehicle_s.map_or("—".into(), |v| format!("{v:.3} s")),
        up_ms as f64 / 1e3,
        ready_wall_s,
        bridge_wall_s.map_or("—".into(), |v| format!("{v:.1} s")),
    );
    // What it said while it waited, as journalctl would show it.
    for l in out.lines().filter(|l| !l.contains(" η̂ [")) {
        eprintln!("{l}");
    }
    eprintln!(
        "motor {MOTOR} in hover: identified +{} s (event +{}), failure mixer acked +{} s (\"failure mixer applied\" +{} s)",
        ms(r.identified_ms),
        ms(r.event_ms),
        ms(r.mixer_ack_ms),
        ms(r.mixer_text_ms)
    );
    for l in bridge.output().lines().filter(|l| {
        l.contains("motor ") || l.contains("acked the") || l.contains("lost") || l.contains("back")
    }) {
        eprintln!("{l}");
    }
    assert!(
        r.identified_ms.is_some_and(|t| t <= 300),
        "identified after {} s",
        ms(r.identified_ms)
    );
    assert!(
        r.wrongly_blamed.is_empty(),
        "also blamed {:?}",
        r.wrongly_blamed
    );
    assert!(
        r.mixer_ack_ms.is_some_and(|t| t <= 400),
        "failure mixer acked after {} s",
        ms(r.mixer_ack_ms)
    );
    bridge.kill();
}

/// `... ready: the mixer script acked the channel, 9.5 s after start, vehicle time 12.345 s`
fn parse_ready(line: &str) -> (Option<f64>, Option<f64>) {
    let number_before = |marker: &str| {
        let head = line.split(marker).next()?;
        head.rsplit([' ', ','])
            .find(|w| !w.is_empty())?
            .parse::<f64>()
            .ok()
    };
    let wall = line
        .contains(" s after start")
        .then(|| number_before(" s after start"))
        .flatten();
    let vehicle = line
        .split("vehicle time ")
        .nth(1)
        .and_then(|v| v.trim_end_matches(" s").trim().parse().ok());
    (wall, vehicle)
}
