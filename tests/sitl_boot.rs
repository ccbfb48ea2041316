//! Real ArduCopter SITL, fresh (-w), shipped .parm and lua/: the scripts start, the vehicle
//! arms in GUIDED with FRAME_CLASS 17, `nfft run` passes its pre-flight and the channel acks.

mod sitl_support;

use sitl_support::bridge::Bridge;
use sitl_support::channel_log::ChannelLog;
use sitl_support::flight::Vehicle;
use sitl_support::gcs::{AUTOPILOT, COMPANION};

#[test]
fn fresh_sitl_arms_in_guided_with_the_scripts_and_the_bridge_running() {
    let Some(v) = Vehicle::boot("boot") else {
        return;
    };
    let gcs = &v.gcs;
    let ready = gcs.wait_for(30.0, "\"NFFT: mixer ready\" from the autopilot", |t| {
        !t.texts_from(AUTOPILOT, "NFFT: mixer ready", 0).is_empty()
    });
    assert_eq!(gcs.param_get("FRAME_CLASS"), Some(17.0));
    let injector = gcs.truth().texts_from(AUTOPILOT, "NFFI:", 0);
    assert!(
        !injector.is_empty(),
        "nfft_inject.lua said nothing at boot: {:?}",
        v.vehicle_texts("")
    );

    let mut bridge = Bridge::start(&v.sitl, "bridge");
    let up = gcs.wait_for(20.0, "\"NFFT: bridge up\" (pre-flight passed)", |t| {
        !t.texts_from(COMPANION, "NFFT: bridge up", 0).is_empty()
    });
    assert!(bridge.running(), "nfft run exited:\n{}", bridge.output());

    gcs.wait_gps(120.0);
    gcs.guided();
    let armed = gcs.arm_when_ready(120.0);
    let hold = gcs.takeoff(sitl_support::flight::ALTITUDE_M);
    let flying = gcs.fly_for(5.0);
    assert!(gcs.truth().armed, "disarmed in flight");
    assert!((gcs.position()[2] - hold[2]).abs() < 1.0);

    let errors: Vec<String> = gcs
        .truth()
        .texts
        .iter()
        .filter(|t| t.component == AUTOPILOT)
        .filter(|t| t.text.contains("Lua") || t.text.contains("NFFT: internal error"))
        .map(|t| t.text.clone())
        .collect();
    assert!(errors.is_empty(), "script errors: {errors:?}");
    assert!(bridge.running(), "nfft run exited:\n{}", bridge.output());

    // The bridge's own .tlog, on the vehicle's clock: every heartbeat frame it sends is acked,
    // and the script's once-a-second health report comes back, throughout the flight.
    std::thread::sleep(std::time::Duration::from_millis(300));
    let log = ChannelLog::read(&bridge.tlog, 8);
    let window = (flying - 5000, flying);
    let acked = log
        .acks
        .iter()
        .filter(|a| a.status == 0 && a.t_ms >= window.0 && a.t_ms <= window.1)
        .count();
    let health = log
        .health
        .iter()
        .filter(|&&t| t >= window.0 && t <= window.1)
        .count();
    eprintln!(
        "boot: mixer ready {:.3} s, bridge up {:.3} s, armed {:.3} s, {acked} acks and {health} health reports in the last 5 s",
        ready as f64 / 1e3,
        up as f64 / 1e3,
        armed as f64 / 1e3
    );
    assert!(acked >= 25, "only {acked} applied acks in 5 s of flight");
    assert!(health >= 4, "only {health} health reports in 5 s of flight");
    gcs.save(&v.sitl.dir);
    bridge.kill();
}
