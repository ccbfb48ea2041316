//! Issue 18: only "not yet up" is waited for. A vehicle file that does not match the vehicle
//! is refused as soon as the parameters are read, with the reasons, even with no time limit
//! on the waits; and `--ready-timeout-s` itself is checked.

mod ready_support;

use std::time::{Duration, Instant};

use ready_support::{port, Run, Sim, NFFT};

#[test]
fn a_wrong_vehicle_file_is_refused_at_once_even_with_no_time_limit() {
    let port = port(2);
    let connect = format!("udpout:127.0.0.1:{port}");
    // Started first: a vehicle not there yet is waited for (with no limit)...
    let mut run = Run::start(&[
        "--connect",
        &connect,
        "--vehicle",
        "params/quad-x.toml",
        "--ready-timeout-s",
        "0",
    ]);
    std::thread::sleep(Duration::from_secs(2));
    assert!(run.running(), "{}", run.output());
    assert!(run.said("(no time limit)"), "{}", run.output());
    // ...but an octocopter is not the quad the file describes: refused, not waited for.
    let _sim = Sim::start(port);
    let started = Instant::now();
    let status = run
        .exited_within(Duration::from_secs(20))
        .unwrap_or_else(|| {
            panic!(
                "still running 20 s after the vehicle came:\n{}",
                run.output()
            )
        });
    let refused_s = started.elapsed().as_secs_f64();
    let out = run.output();
    assert!(!status.success(), "{out}");
    for needle in [
        "the vehicle is not set up for the bridge",
        "SERVO5_FUNCTION is 37 (motor 5), but the vehicle file has 4 motors",
    ] {
        assert!(out.contains(needle), "`{needle}` not in:\n{out}");
    }
    assert!(
        !out.contains("waiting for the scripts' parameters"),
        "{out}"
    );
    assert!(!out.contains("first channel ack"), "{out}");
    // The vehicle's boot and the parameter read are all it took.
    assert!(
        refused_s < 10.0,
        "refused {refused_s:.1} s after the vehicle started:\n{out}"
    );
    eprintln!("refused {refused_s:.1} s after the vehicle started");
}

#[test]
fn the_ready_timeout_is_checked() {
    for bad in ["nan", "-1", "inf", "1e9", "soon"] {
        let out = std::process::Command::new(NFFT)
            .arg("run")
            .arg(format!("--ready-timeout-s={bad}"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{bad}: accepted");
        assert!(err.contains("--ready-timeout-s"), "{bad}: {err}");
    }
}

/// Issue 15: nfft_mixer.lua takes TUNNEL frames only from NFFT_CSYS/NFFT_CCMP and refuses the
/// rest without a word to the sender. A bridge started with other ids would be refused frame
/// by frame in silence; the pre-flight refuses it instead, and says how to fix it.
#[test]
fn a_bridge_whose_ids_the_script_refuses_is_refused_with_the_fix() {
    // Clear of the 19000..20600 the other ready tests spread over.
    let port = port(2) + 1600;
    let connect = format!("udpout:127.0.0.1:{port}");
    let _sim = Sim::start(port);
    let mut run = Run::start(&[
        "--connect",
        &connect,
        "--compid",
        "190",
        "--ready-timeout-s",
        "30",
    ]);
    let status = run
        .exited_within(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("still running after 30 s:\n{}", run.output()));
    let out = run.output();
    assert!(!status.success(), "{out}");
    for needle in [
        "the vehicle is not set up for the bridge",
        "nfft_mixer.lua accepts TUNNEL frames only from system 1 (NFFT_CSYS 0: the vehicle's own), component 191 (NFFT_CCMP), but the bridge sends as system 1, component 190",
        "run with --sysid 1 --compid 191, or set NFFT_CSYS 1 and NFFT_CCMP 190",
    ] {
        assert!(out.contains(needle), "`{needle}` not in:\n{out}");
    }
    assert!(!out.contains("first channel ack"), "{out}");
}
