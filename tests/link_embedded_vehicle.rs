//! The bridge's start against the embedded vehicle (`nfft sim`: simulator + real lua/ scripts
//! behind a SITL-like UDP endpoint): it passes the pre-flight checks as a correctly set-up
//! vehicle would, gets every stream it asks for, and decodes them into sensible samples.

use std::path::Path;
use std::time::Duration;

use nfft::link::{LinkConfig, VehicleRequirements};
use nfft::model::Vehicle;
use nfft::run::{connect_and_check, StartupConfig};
use nfft::sim::SimVehicleConfig;
use nfft::sitl::embedded::EmbeddedVehicle;
use nfft::sitl::runner::{serve, RunnerConfig};
use nfft::sitl::SitlEndpoint;
use nfft::telemetry::{SampleData, TelemetryConfig};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn starts_on_the_embedded_vehicle_over_udp_and_decodes_its_streams() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let vehicle = Vehicle::load(root.join("params/sitl-octa.toml")).unwrap();
    let requirements = VehicleRequirements::for_vehicle(&vehicle, "params/sitl-octa.toml", false);
    let motor_count = vehicle.motor_count();
    // The embedded vehicle holds a Lua VM (not Send): it runs on a thread of its own, with
    // its own runtime, as `nfft sim` would run it in a process of its own.
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = socket.local_addr().unwrap();
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let sim_vehicle = vehicle.clone();
    let server = std::thread::spawn(move || {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let sim = EmbeddedVehicle::new(
            sim_vehicle,
            SimVehicleConfig::default(),
            Some(&root.join("lua")),
            &[&root.join("params/sitl-octa.parm")],
            Some(0),
        )
        .unwrap();
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            socket.set_nonblocking(true).unwrap();
            let socket = tokio::net::UdpSocket::from_std(socket).unwrap();
            serve(
                sim,
                SitlEndpoint::new(1, motor_count),
                socket,
                RunnerConfig::default(),
                stop_rx,
                None,
            )
            .await
            .1
        })
    });

    let mut vehicle = connect_and_check(StartupConfig {
        link: LinkConfig::new(format!("udpout:{addr}").parse().unwrap()),
        telemetry: TelemetryConfig::default(),
        requirements,
        connect_timeout: Duration::from_secs(5),
        sample_capacity: 4096,
    })
    .await
    .unwrap();
    assert_eq!(vehicle.output.frame_class, 17);
    assert_eq!(vehicle.output.motor_servos, (1..=8).collect::<Vec<u8>>());

    let (mut imu, mut servo, mut esc, mut fz) = (0u32, 0u32, 0u32, 0.0);
    let until = tokio::time::Instant::now() + Duration::from_secs(2);
    while let Ok(Some(s)) = tokio::time::timeout_at(until, vehicle.samples.recv()).await {
        match s.data {
            SampleData::Imu(i) => {
                imu += 1;
                fz += i.specific_force_body_mps2.z;
            }
            SampleData::Servo(s) => {
                servo += 1;
                // Disarmed on the ground: every motor output at MOT_PWM_MIN.
                assert_eq!(&s.pwm_us[..8], &[1000; 8]);
            }
            SampleData::Esc(_) => esc += 1,
            _ => {}
        }
    }
    let health = vehicle.telemetry_health.borrow().clone();
    let granted: Vec<&str> = health.grants.iter().map(|g| g.message_name).collect();
    println!(
        "granted {granted:?}; in 2 s: {imu} IMU, {servo} servo, {esc} ESC samples; problems {:?}",
        health.problems
    );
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
    assert!(imu > 200, "{imu} IMU samples in 2 s at 200 Hz");
    assert!(servo > 200);
    // At rest, specific force is −g along body z.
    assert!(
        (fz / f64::from(imu) + 9.81).abs() < 0.1,
        "{}",
        fz / f64::from(imu)
    );
    assert!(health.problems.is_empty(), "{:?}", health.problems);
    let counters = vehicle.link_status.borrow().counters;
    assert_eq!(
        counters.crc_errors + counters.parse_errors,
        0,
        "{counters:?}"
    );

    vehicle.telemetry_task.abort();
    vehicle.link_task.abort();
    stop_tx.send(true).unwrap();
    let stats = server.join().unwrap();
    println!("runner: {stats:?}");
}
