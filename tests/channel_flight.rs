//! The channel end to end on the embedded vehicle: the Rust sender drives the real scripts
//! over the scripting serial port while the simulated octocopter hovers. The packed nominal
//! table flies as the scripts' own; a channel-commanded injection fails motor 1 for its
//! duration; silence trips the watchdog and the vehicle keeps flying on the nominal mixer.

use std::path::Path;

use nfft::channel::transport::SerialReplies;
use nfft::channel::{Uplink, UplinkConfig};
use nfft::model::Vehicle;
use nfft::sim::SimVehicleConfig;
use nfft::sitl::embedded::EmbeddedVehicle;
use nfft::sitl::runner::SimulatedAutopilot;
use nfft::sitl::Autopilot;

struct Bench {
    ev: EmbeddedVehicle,
    up: Uplink,
    rx: SerialReplies,
    link: bool,
}

impl Bench {
    fn run(&mut self, seconds: f64) {
        let n = (seconds / self.ev.dt_s()).round() as usize;
        for _ in 0..n {
            self.ev.step();
            let now_ms = self.ev.time_us() / 1000;
            if !self.link {
                continue;
            }
            if let Some(f) = self.up.poll(now_ms) {
                self.ev.serial_push(0, f).unwrap();
            }
            let bytes = self.ev.serial_take(0).unwrap();
            self.rx.feed(&mut self.up, now_ms, &bytes);
        }
    }

    fn texts_with(&self, needle: &str) -> usize {
        self.ev.host().state().texts_with(needle).len()
    }
}

#[test]
fn sender_flies_the_embedded_octa_through_injection_and_link_loss() {
    let v = Vehicle::load("params/sitl-octa.toml").unwrap();
    let ev = EmbeddedVehicle::new(
        v,
        SimVehicleConfig::default(),
        Some(Path::new("lua")),
        &[Path::new("params/sitl-octa.parm")],
        Some(0),
    )
    .unwrap();
    // NFFI_ENABLE is the injection script's own parameter: a fresh vehicle ignores .parm lines
    // for it, so it is enabled the way a SITL user does, by PARAM_SET once the scripts run.
    let mut ev = ev;
    assert!(ev.param_set("NFFI_ENABLE", 1.0));
    let mut b = Bench {
        ev,
        up: Uplink::new(UplinkConfig::default()),
        rx: SerialReplies::default(),
        link: true,
    };
    b.run(1.0);
    let nominal = b.ev.host().state().motors.table().unwrap();
    b.up.set_table(&nominal).unwrap();
    b.up.set_feedforward([0.0, 0.0, 0.0]).unwrap();
    b.ev.arm().unwrap();
    b.ev.takeoff(10.0).unwrap();
    b.run(15.0);
    assert_eq!(
        b.up.applied_table(),
        b.ev.host().state().motors.table().as_ref(),
        "the sender's record is the vehicle's table"
    );
    let s = b.ev.snapshot();
    assert!(
        (s.position_ned_m.z + 10.0).abs() < 0.5,
        "hover on the packed table: altitude {}",
        -s.position_ned_m.z
    );
    assert!(b.up.link_up(b.ev.time_us() / 1000));
    let stats = b.up.stats();
    assert_eq!(stats.acks_rejected, 0, "{stats:?}");
    assert!(stats.acks_applied > 100, "{stats:?}");

    // Motor 1 forced off for 2 s through the channel (NFFI_ENABLE set above).
    let yaw0 = b.ev.snapshot().attitude.euler_angles().2;
    b.up.inject(1, 0.0, 2000).unwrap();
    b.run(1.0);
    assert_eq!(
        b.up.stats().last_command_result,
        Some((
            nfft::channel::message::kind::INJECT,
            nfft::channel::AckStatus::Applied
        ))
    );
    assert_eq!(
        b.ev.snapshot().servo_pwm_us[0],
        1000,
        "motor 1 held at MOT_PWM_MIN"
    );
    let yaw1 = b.ev.snapshot().attitude.euler_angles().2;
    assert!(
        (yaw1 - yaw0).abs().to_degrees() > 1.0,
        "no yaw departure with motor 1 off: {yaw0} → {yaw1}"
    );
    b.run(1.5);
    assert!(
        b.ev.snapshot().servo_pwm_us[0] > 1100,
        "motor 1 back after the injection's 2 s"
    );
    assert_eq!(b.texts_with("NFFI: motor 1 released (time limit)"), 1);

    // The companion goes silent: the watchdog restores the nominal mixer; the vehicle flies on.
    b.run(5.0);
    b.link = false;
    b.run(2.0);
    assert_eq!(
        // The wording after "no valid frame" (the timeout) is the script's to choose.
        b.texts_with("NFFT: nominal mixer restored: no valid frame"),
        1
    );
    assert_eq!(b.ev.host().state().motors.table().unwrap(), nominal);
    b.run(5.0);
    let s = b.ev.snapshot();
    assert!(
        (s.position_ned_m.z + 10.0).abs() < 1.5,
        "altitude after the link loss {}",
        -s.position_ned_m.z
    );
    assert!(
        b.ev.host().errors().is_empty(),
        "{:?}",
        b.ev.host().errors()
    );
}
