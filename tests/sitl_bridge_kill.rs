//! The bridge SIGKILLed during a failure on real ArduCopter SITL: the mixer script's watchdog
//! restores the nominal mixer by itself, the vehicle keeps flying on it, and a restarted
//! bridge identifies the failure again and re-applies its mixer. All in vehicle time.

mod sitl_support;

use sitl_support::channel_log::ChannelLog;
use sitl_support::flight::Vehicle;
use sitl_support::gcs::Setpoint;
use sitl_support::gcs::{AUTOPILOT, COMPANION};
use sitl_support::metrics::excursion;

const MOTOR: u8 = 6;

#[test]
fn bridge_killed_during_a_failure_then_restarted() {
    let Some(v) = Vehicle::boot("kill") else {
        return;
    };
    let gcs = &v.gcs;
    v.wait_scripts();
    let (mut first, _) = v.start_bridge("bridge-1");
    let hold = v.take_off();
    let sp = Setpoint::Hold {
        ned: hold,
        yaw: 0.0,
    };
    gcs.set_setpoint(Some(sp));
    gcs.fly_for(3.0);
    gcs.param_set("SIM_ENGINE_MUL", 0.0);
    let onset = gcs.param_set("SIM_ENGINE_FAIL", (1u32 << (MOTOR - 1)) as f32);
    gcs.wait_for(1.0, "the first bridge's identification", |t| {
        !t.texts_from(
            COMPANION,
            &format!("NFFT: motor {MOTOR} failed"),
            onset.after_ms,
        )
        .is_empty()
    });
    gcs.fly_for(1.5);
    assert!(first.running(), "nfft run exited:\n{}", first.output());
    let killed_ms = gcs.now_ms();
    first.kill();
    let log = ChannelLog::read(&first.tlog, 8);
    let last_frame_ms = log.sent.last().map(|s| s.t_ms).unwrap_or(0);

    let restored = gcs.wait_for(2.0, "the script's own revert", |t| {
        !t.texts_from(
            AUTOPILOT,
            "NFFT: nominal mixer restored: no valid frame",
            killed_ms,
        )
        .is_empty()
    });
    let text = gcs.truth().texts_from(
        AUTOPILOT,
        "NFFT: nominal mixer restored: no valid frame",
        killed_ms,
    )[0]
    .clone();
    let revert_ms = text.after_ms.saturating_sub(killed_ms);
    let until = gcs.fly_for(3.0);
    let on_nominal = excursion(&gcs.truth(), &sp, restored, until);
    assert!(gcs.truth().armed, "disarmed after the revert");

    let (second, up) = v.start_bridge("bridge-2");
    let again = gcs.wait_for(5.0, "the restarted bridge's identification", |t| {
        !t.texts_from(COMPANION, &format!("NFFT: motor {MOTOR} failed"), up)
            .is_empty()
    });
    gcs.fly_for(1.0);
    std::thread::sleep(std::time::Duration::from_millis(300));
    let log2 = ChannelLog::read(&second.tlog, 8);
    let reapplied = log2
        .first_applied(up, |s| s.throttle_spread.is_some_and(|d| d > 0.05))
        .map(|a| a.t_ms);
    gcs.param_set("SIM_ENGINE_FAIL", 0.0);
    gcs.fly_for(2.0);
    gcs.save(&v.sitl.dir);
    eprintln!(
        "kill: killed at {:.3} s (last frame sent {:.3} s), script revert +{:.3} s, then on the nominal mixer with motor {MOTOR} dead: tilt {:.1}°, yaw {:.1}°, drift {:.2} m, altitude {:.2} m; restarted bridge up {:.3} s after the kill, identified +{:.3} s after up, failure mixer acked +{} s",
        killed_ms as f64 / 1e3,
        last_frame_ms as f64 / 1e3,
        revert_ms as f64 / 1e3,
        on_nominal.tilt_deg,
        on_nominal.yaw_deg,
        on_nominal.cross_track_m,
        on_nominal.altitude_m,
        (up - killed_ms) as f64 / 1e3,
        (again - up) as f64 / 1e3,
        reapplied.map_or("—".into(), |t| format!("{:.3}", (t - up) as f64 / 1e3)),
    );
    assert!(
        revert_ms <= 500,
        "the script reverted {revert_ms} ms after the kill"
    );
    assert!(
        on_nominal.altitude_m < 2.0 && on_nominal.tilt_deg < 30.0,
        "{on_nominal:?}"
    );
    assert!(
        reapplied.is_some(),
        "the restarted bridge never had a failure mixer acked"
    );
}
