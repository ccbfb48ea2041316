//! `nfft run`'s start against a pymavlink vehicle: it refuses a vehicle not set up for the
//! bridge (saying what to fix) at once, waits for scripts that have not started (bounded),
//! accepts any frame in --shadow, requests its streams itself, and gives up on a silent
//! address within its bound.

mod pymavlink_support;

use std::time::Duration;

use nfft::link::{LinkConfig, VehicleRequirements};
use nfft::model::Vehicle;
use nfft::run::{connect_and_check, ReadyStep, StartupConfig, StartupError};
use nfft::telemetry::{SampleData, TelemetryConfig};
use pymavlink_support::{free_udp_port, python, Peer};

fn config(port: u16, shadow: bool) -> StartupConfig {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/params/sitl-octa.toml");
    let vehicle = Vehicle::load(path).unwrap();
    StartupConfig {
        link: LinkConfig::new(format!("udpout:127.0.0.1:{port}").parse().unwrap()),
        telemetry: TelemetryConfig::default(),
        requirements: VehicleRequirements::for_vehicle(&vehicle, "params/sitl-octa.toml", shadow),
        connect_timeout: Duration::from_secs(5),
        sample_capacity: 1024,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refuses_a_vehicle_without_the_scripting_frame_and_says_what_to_fix() {
    let Some(py) = python() else { return };
    let port = free_udp_port();
    let _peer = Peer::spawn(
        &py,
        &[
            "--link",
            &format!("udpin:127.0.0.1:{port}"),
            "--param",
            "FRAME_CLASS=3",
            "--param",
            "NFFT_ENABLE=none",
            "--param",
            "SERVO2_FUNCTION=0",
        ],
    );
    let err = match connect_and_check(config(port, false)).await {
        Err(e) => e,
        Ok(_) => panic!("started on a FRAME_CLASS 3 vehicle"),
    };
    assert!(matches!(err, StartupError::Preflight(_)), "{err}");
    let text = err.to_string();
    println!("{text}");
    for needle in [
        "FRAME_CLASS is 3: expected 17",
        // The peer never had the other two; with a wrong FRAME_CLASS beside them, their
        // absence is listed, not waited for.
        "scripts are not running: their parameters [\"NFFT_ENABLE\", \"NFFT_TRANSPORT\", \"NFFT_FRAME\", \"NFFT_CSYS\", \"NFFT_CCMP\"] are absent",
        "motor 2: the vehicle file puts it on SERVO2, but the vehicle drives it from no servo output",
    ] {
        assert!(text.contains(needle), "`{needle}` not in:\n{text}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shadow_starts_on_any_frame_class_and_requests_its_streams() {
    let Some(py) = python() else { return };
    let port = free_udp_port();
    let _peer = Peer::spawn(
        &py,
        &[
            "--link",
            &format!("udpin:127.0.0.1:{port}"),
            "--param",
            "FRAME_CLASS=3",
        ],
    );
    let mut vehicle = connect_and_check(config(port, true)).await.unwrap();
    assert_eq!(vehicle.output.frame_class, 3);
    assert_eq!(vehicle.output.thrust_expo, 0.65);
    let mut imu = 0;
    let until = tokio::time::Instant::now() + Duration::from_secs(2);
    while let Ok(Some(s)) = tokio::time::timeout_at(until, vehicle.samples.recv()).await {
        if matches!(s.data, SampleData::Imu(_)) {
            imu += 1;
        }
    }
    let health = vehicle.telemetry_health.borrow().clone();
    let granted: Vec<&str> = health.grants.iter().map(|g| g.message_name).collect();
    assert_eq!(
        granted,
        [
            "HIGHRES_IMU",
            "ATTITUDE_QUATERNION",
            "LOCAL_POSITION_NED",
            "SERVO_OUTPUT_RAW",
            "ESC_TELEMETRY_1_TO_4"
        ],
        "{health:?}"
    );
    // 200 Hz requested; the grant takes a moment, so count at least 1 s worth.
    assert!(imu >= 200, "{imu} IMU samples in 2 s at 200 Hz");
    vehicle.link_task.abort();
    vehicle.telemetry_task.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_address_is_reported_within_the_connect_timeout() {
    let port = free_udp_port();
    let mut cfg = config(port, false);
    cfg.connect_timeout = Duration::from_millis(1500);
    let start = std::time::Instant::now();
    let err = match connect_and_check(cfg).await {
        Err(e) => e.to_string(),
        Ok(_) => panic!("connected to nobody"),
    };
    assert!(start.elapsed() < Duration::from_secs(3));
    assert!(
        err.starts_with(&format!(
            "no HEARTBEAT from vehicle system 1 on udpout:127.0.0.1:{port} within 2 s"
        )),
        "{err}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scripts_not_started_are_waited_for_within_the_bound_and_the_step_is_named() {
    let Some(py) = python() else { return };
    let port = free_udp_port();
    // Set up right, but the scripts never create their parameters: "not yet", for ever.
    let _peer = Peer::spawn(
        &py,
        &[
            "--link",
            &format!("udpin:127.0.0.1:{port}"),
            "--param",
            "NFFT_ENABLE=none",
        ],
    );
    let mut cfg = config(port, false);
    cfg.connect_timeout = Duration::from_secs(3);
    let start = std::time::Instant::now();
    let err = match connect_and_check(cfg).await {
        Err(e) => e,
        Ok(_) => panic!("started with no scripts running"),
    };
    let waited = start.elapsed();
    let text = err.to_string();
    println!("{text} (after {:.1} s)", waited.as_secs_f64());
    assert!(
        matches!(
            err,
            StartupError::NotReady {
                step: ReadyStep::ScriptParameters,
                ..
            }
        ),
        "{text}"
    );
    assert!(
        text.starts_with("the vehicle was not ready within 3 s: still waiting for the scripts' parameters (NFFT_ENABLE, NFFT_TRANSPORT, NFFT_FRAME, NFFT_CSYS, NFFT_CCMP absent"),
        "{text}"
    );
    // It waited the bound for that step (the HEARTBEAT and the first read come before it).
    assert!(waited >= Duration::from_secs(3), "gave up after {waited:?}");
    assert!(waited < Duration::from_secs(12), "waited {waited:?}");
}
