//! Issue 18: `nfft run` started before the vehicle, as on a companion that boots faster than
//! the flight controller it is powered with. It waits (saying each step once), and when
//! `nfft sim` comes up it goes through the pre-flight, gets the script's first channel ack,
//! and then identifies a motor failed in flight. The real binaries throughout.

mod ready_support;

use std::time::{Duration, Instant};

use ready_support::{port, Gcs, Run, Sim};

#[test]
fn the_bridge_started_before_the_vehicle_waits_for_it_then_works() {
    let port = port(0);
    let connect = format!("udpout:127.0.0.1:{port}");
    let mut run = Run::start(&["--connect", &connect, "--ready-timeout-s", "60"]);
    // Nothing is there yet: it must wait, not exit, and say what it waits for once, however
    // often the link retries meanwhile (its watchdog reopens it every 3 s).
    std::thread::sleep(Duration::from_secs(7));
    assert!(
        run.running(),
        "nfft run exited with no vehicle:\n{}",
        run.output()
    );
    assert_eq!(
        run.count("waiting for the HEARTBEAT"),
        1,
        "{}",
        run.output()
    );
    assert!(!run.said("reading its parameters"), "{}", run.output());

    let _sim = Sim::start(port);
    let sim_started = Instant::now();
    assert!(
        run.wait_said(
            "ready: the mixer script acked the channel",
            Duration::from_secs(60)
        ),
        "not ready 60 s after the vehicle started:\n{}",
        run.output()
    );
    let ready_s = sim_started.elapsed().as_secs_f64();
    let out = run.output();
    for step in [
        "waiting for the HEARTBEAT",
        "reading its parameters",
        "waiting for the mixer script's first channel ack",
        "ready: the mixer script acked the channel",
    ] {
        assert_eq!(
            out.matches(step).count(),
            1,
            "`{step}` not said once:\n{out}"
        );
    }
    // Whether the scripts were still starting when the parameters were read depends on the
    // race; if it was waited for, it was said once.
    assert!(
        out.matches("waiting for the scripts' parameters").count() <= 1,
        "{out}"
    );
    // In order.
    let at = |s: &str| out.find(s).unwrap();
    assert!(at("waiting for the HEARTBEAT") < at("reading its parameters"));
    assert!(at("reading its parameters") < at("first channel ack"));
    assert!(at("first channel ack") < at("ready:"));
    // Not a terminal: one line per note, no carriage returns (what journalctl shows).
    assert!(!out.contains('\r'), "{out:?}");

    let gcs = Gcs::connect(port);
    gcs.take_off(&run);
    gcs.fail_motor_6_and_see_it_handled(&run);
    assert!(run.running(), "nfft run ended:\n{}", run.output());
    let status = run.interrupt();
    let out = run.output();
    assert!(
        status.is_some_and(|s| s.success()),
        "nfft run did not stop cleanly:\n{out}"
    );
    let ready_line = out.lines().find(|l| l.contains("ready:")).unwrap_or("");
    eprintln!("vehicle started 7 s after the bridge; ready {ready_s:.1} s after the vehicle started\n{ready_line}");
}
