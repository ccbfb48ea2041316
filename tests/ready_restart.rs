//! Issue 18, lost and back: the vehicle (`nfft sim`) killed and started again twice under one
//! running `nfft run` — at once (a reboot the link's watchdog may not notice: the vehicle's
//! clock going back, or its telemetry stopping while it still beats, tells) and after 5 s away (the watchdog declares the loss). Each
//! time the bridge says it lost the vehicle, runs the pre-flight again, gets the script's ack
//! and says it is back from nominal; then, without a restart, it identifies a motor failed in
//! flight and the vehicle acks its mixer.

mod ready_support;

use std::time::{Duration, Instant};

use ready_support::{port, Gcs, Run, Sim};

#[test]
fn the_vehicle_restarted_under_a_running_bridge_is_served_again() {
    let port = port(1);
    let connect = format!("udpout:127.0.0.1:{port}");
    let sim = Sim::start(port);
    let mut run = Run::start(&["--connect", &connect, "--ready-timeout-s", "60"]);
    assert!(
        run.wait_said(
            "ready: the mixer script acked the channel",
            Duration::from_secs(60)
        ),
        "{}",
        run.output()
    );

    let mut backs = Vec::new();
    let mut sim = Some(sim);
    for (k, away) in [Duration::from_millis(200), Duration::from_secs(5)]
        .into_iter()
        .enumerate()
    {
        sim.take().unwrap().kill();
        std::thread::sleep(away);
        sim = Some(Sim::start(port));
        let restarted = Instant::now();
        let wanted = k + 1;
        let until = Instant::now() + Duration::from_secs(60);
        while run.count("back: pre-flight passed again") < wanted && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(50));
        }
        assert_eq!(
            run.count("back: pre-flight passed again"),
            wanted,
            "not back within 60 s of restart {wanted}:\n{}",
            run.output()
        );
        backs.push((away, restarted.elapsed().as_secs_f64()));
        assert!(run.running(), "{}", run.output());
    }
    let out = run.output();
    // Each return was preceded by the news of the loss or of the reboot.
    let lost = out.matches("vehicle lost (").count();
    // A quick restart shows as a clock that went back or as telemetry that stopped.
    let rebooted = out
        .matches("the vehicle rebooted (its clock went back")
        .count()
        + out.matches("telemetry stopped for").count();
    assert_eq!(lost + rebooted, 2, "{out}");
    assert!(lost >= 1, "5 s away and no loss declared:\n{out}");

    let gcs = Gcs::connect(port);
    gcs.take_off(&run);
    gcs.fail_motor_6_and_see_it_handled(&run);
    let status = run.interrupt();
    let out = run.output();
    assert!(status.is_some_and(|s| s.success()), "{out}");
    assert!(!out.contains('\r'), "{out:?}");
    for (away, back) in &backs {
        eprintln!(
            "vehicle away {:.1} s: bridge back {back:.1} s after the vehicle restarted",
            away.as_secs_f64()
        );
    }
    eprintln!("losses declared {lost}, reboots seen by the clock {rebooted}");
    for l in out.lines().filter(|l| {
        l.contains("vehicle lost")
            || l.contains("rebooted")
            || l.contains("telemetry stopped")
            || l.contains("back:")
            || l.contains("ready:")
    }) {
        eprintln!("{l}");
    }
    drop(sim);
}
