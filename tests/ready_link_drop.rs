//! Issue 18, lost and back in flight: the link between `nfft run` and a flying `nfft sim` is
//! cut both ways for 4 s while motor 6 is failed and the bridge's failure mixer is on. The
//! vehicle (not rebooted, its scripts running) goes back to its nominal mixer by the script's
//! own watchdog; the bridge declares the loss, and when the link is back it runs the
//! pre-flight again, commands the nominal mixer (acked), restarts its estimator and allocation
//! from nominal, and identifies the still-failed motor again with a new failure mixer acked —
//! all in the same `nfft run` process.

mod ready_support;

use std::time::{Duration, Instant};

use ready_support::{port, Gcs, Relay, Run, Sim};

#[test]
fn a_link_cut_in_flight_is_recovered_from_nominal_without_a_restart() {
    let port = port(3);
    let _sim = Sim::start(port);
    let relay = Relay::start(port);
    let connect = format!("udpout:127.0.0.1:{}", relay.port);
    let mut run = Run::start(&["--connect", &connect, "--ready-timeout-s", "60"]);
    assert!(
        run.wait_said(
            "ready: the mixer script acked the channel",
            Duration::from_secs(60)
        ),
        "{}",
        run.output()
    );
    let gcs = Gcs::connect(port);
    gcs.take_off(&run);

    let mut inject = gcs.fail_motor_6_for(25);
    let handled = |k: usize| {
        run.count("motor 6 Identified") >= k
            && run.count("the vehicle acked the failure mixer") >= k
    };
    let until = Instant::now() + Duration::from_secs(20);
    while !handled(1) && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(handled(1), "first identification:\n{}", run.output());
    std::thread::sleep(Duration::from_secs(1));

    relay.cut(true);
    let cut_at = Instant::now();
    assert!(
        run.wait_said("vehicle lost (", Duration::from_secs(10)),
        "no loss declared:\n{}",
        run.output()
    );
    let lost_after = cut_at.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_secs(4).saturating_sub(cut_at.elapsed()));
    relay.cut(false);
    let back_at = Instant::now();
    assert!(
        run.wait_said("back: pre-flight passed again", Duration::from_secs(20)),
        "not back:\n{}",
        run.output()
    );
    let back_after = back_at.elapsed().as_secs_f64();
    // The new session starts from nominal, and the vehicle acks it...
    assert!(
        run.wait_said(
            "the vehicle acked the nominal mixer",
            Duration::from_secs(5)
        ),
        "{}",
        run.output()
    );
    // ...then its fresh estimator finds the motor that is still failed, and its mixer is acked.
    let until = Instant::now() + Duration::from_secs(15);
    while !handled(2) && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(50));
    }
    let again_after = back_at.elapsed().as_secs_f64();
    assert!(
        handled(2),
        "not identified again after the link came back:\n{}",
        run.output()
    );
    assert!(run.running(), "{}", run.output());
    let _ = inject.kill();
    let _ = inject.wait();
    let status = run.interrupt();
    let out = run.output();
    assert!(status.is_some_and(|s| s.success()), "{out}");
    assert!(!out.contains('\r'), "{out:?}");
    // In this order: failure acked, lost, back, nominal acked, then identified again and the
    // failure acked. The last two are printed as the bridge's report shows them, and the ack
    // may be in a report before the event is (both carry their vehicle times), so their
    // order between themselves is not asserted.
    let at = |s: &str, from: usize| out[from..].find(s).map(|i| i + from);
    let lost = at("vehicle lost (", 0).unwrap();
    let back = at("back: pre-flight passed again", lost).expect("back after lost");
    let nominal = at("the vehicle acked the nominal mixer", back).expect("nominal after back");
    assert!(at("motor 6 Identified", nominal).is_some(), "{out}");
    assert!(
        at("the vehicle acked the failure mixer", nominal).is_some(),
        "{out}"
    );
    eprintln!(
        "link cut 4 s: loss declared {lost_after:.1} s after the cut; back {back_after:.1} s after the link returned; motor 6 identified and mixer acked again {again_after:.1} s after it"
    );
    for l in out.lines().filter(|l| !l.contains(" η̂ [")) {
        eprintln!("{l}");
    }
}
