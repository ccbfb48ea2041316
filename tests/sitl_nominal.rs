//! A nominal flight on real ArduCopter SITL with `nfft run` attached: a minute of hover,
//! forward flight and a square with yaw, no motor failed. The bridge must identify nothing,
//! change no mixer, and leave the vehicle flying what it is commanded.

mod sitl_support;

use nfft::channel::message::kind;
use sitl_support::channel_log::ChannelLog;
use sitl_support::flight::{fly_leg, fly_square, speed_error, Vehicle, FORWARD_MPS};
use sitl_support::gcs::{Setpoint, COMPANION};

#[test]
fn sixty_seconds_of_nominal_flight_change_nothing() {
    let Some(v) = Vehicle::boot("nominal") else {
        return;
    };
    let gcs = &v.gcs;
    v.wait_scripts();
    let (bridge, _) = v.start_bridge("bridge");
    let hold = v.take_off();
    let start = gcs.now_ms();
    gcs.set_setpoint(Some(Setpoint::Hold {
        ned: hold,
        yaw: 0.0,
    }));
    gcs.fly_for(10.0);
    let (far, out) = fly_leg(gcs, hold, [1.0, 0.0], 60.0, FORWARD_MPS);
    let (back, home) = fly_leg(gcs, far, [-1.0, 0.0], 60.0, FORWARD_MPS);
    let mut legs = vec![out, home];
    legs.extend(fly_square(gcs, back, 20.0, 5.0));
    let end = gcs.now_ms();
    gcs.save(&v.sitl.dir);
    std::thread::sleep(std::time::Duration::from_millis(300));
    let log = ChannelLog::read(&bridge.tlog, 8);
    let t = gcs.truth();
    let blamed = t.texts_from(COMPANION, "failed", start);
    let mixers = log
        .sent
        .iter()
        .filter(|s| s.t_ms >= start && (s.kind == kind::MIXER || s.kind == kind::REVERT))
        .count();
    let speed_err = speed_error(&t, &legs);
    let ff = log.max_horizontal_feedforward(start, end);
    eprintln!(
        "nominal: {:.1} s of flight, {} identification texts, {} bridge events, {mixers} mixer/revert frames, worst speed error on the legs {speed_err:.2} m/s, largest horizontal feed-forward {ff:.2} m/s²",
        (end - start) as f64 / 1e3,
        blamed.len(),
        bridge.events().len(),
    );
    assert!(end - start >= 60_000, "only {} ms of flight", end - start);
    assert!(t.armed);
    assert!(
        blamed.is_empty(),
        "identified in nominal flight: {blamed:?}"
    );
    assert!(
        bridge.events().is_empty(),
        "bridge events: {:?}",
        bridge.events()
    );
    assert_eq!(mixers, 0, "the bridge changed the mixer in nominal flight");
    assert!(
        speed_err <= 1.0,
        "with the bridge the vehicle flew {speed_err:.2} m/s off the commanded speed (its feed-forward reached {ff:.2} m/s²)"
    );
}
