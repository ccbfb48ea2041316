//! The bridge's start against the embedded vehicle (`nfft sim`: simulator + real lua/ scripts
//! behind a SITL-like UDP endpoint): it passes the pre-flight checks as a correctly set-up
//! vehicle would, gets every stream it asks for, and decodes them into sensible samples.

use std::path::Path;
use std::time::Duration;

use nfft::link::LinkState;

mod pty_support;
use nfft::link::{LinkConfig, VehicleRequirements};
use nfft::model::Vehicle;
use nfft::run::{connect_and_check, StartupConfig};
use nfft::sim::SimVehicleConfig;
use nfft::sitl::embedded::EmbeddedVehicle;
use nfft::sitl::runner::RunnerStats;
use nfft::sitl::runner::{serve, RunnerConfig};
use nfft::sitl::SitlEndpoint;
use nfft::telemetry::{SampleData, TelemetryConfig};

/// Serves a freshly booted embedded vehicle on `socket`. It holds a Lua VM (not Send), so it
/// runs on a thread of its own with its own runtime, as `nfft sim` would in its own process.
fn spawn_embedded(
    vehicle: Vehicle,
    motor_count: usize,
    socket: std::net::UdpSocket,
) -> (
    tokio::sync::watch::Sender<bool>,
    std::thread::JoinHandle<RunnerStats>,
) {
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let server = std::thread::spawn(move || {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let sim = EmbeddedVehicle::new(
            vehicle,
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
                None,
            )
            .await
            .1
        })
    });
    (stop_tx, server)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn starts_on_the_embedded_vehicle_over_udp_and_decodes_its_streams() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let vehicle = Vehicle::load(root.join("params/sitl-octa.toml")).unwrap();
    let requirements = VehicleRequirements::for_vehicle(&vehicle, "params/sitl-octa.toml", false);
    let motor_count = vehicle.motor_count();
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = socket.local_addr().unwrap();
    let (stop_tx, server) = spawn_embedded(vehicle.clone(), motor_count, socket);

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

/// The vehicle goes away for 5 s and comes back rebooted (so it has forgotten the stream
/// intervals): the link notices, reconnects, the telemetry task asks for the streams again and
/// samples flow as before.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_vehicle_gone_5_s_and_rebooted_is_found_again_and_streams_resume() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let vehicle = Vehicle::load(root.join("params/sitl-octa.toml")).unwrap();
    let requirements = VehicleRequirements::for_vehicle(&vehicle, "params/sitl-octa.toml", false);
    let motor_count = vehicle.motor_count();
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = socket.local_addr().unwrap();
    let (stop_tx, server) = spawn_embedded(vehicle.clone(), motor_count, socket);
    let mut bridge = connect_and_check(StartupConfig {
        link: LinkConfig::new(format!("udpout:{addr}").parse().unwrap()),
        telemetry: TelemetryConfig::default(),
        requirements,
        connect_timeout: Duration::from_secs(5),
        sample_capacity: 4096,
    })
    .await
    .unwrap();

    async fn imu_in(bridge: &mut nfft::run::ConnectedVehicle, d: Duration) -> u32 {
        let mut n = 0;
        let until = tokio::time::Instant::now() + d;
        while let Ok(Some(s)) = tokio::time::timeout_at(until, bridge.samples.recv()).await {
            if matches!(s.data, SampleData::Imu(_)) {
                n += 1;
            }
        }
        n
    }
    assert!(imu_in(&mut bridge, Duration::from_secs(1)).await > 100);

    stop_tx.send(true).unwrap();
    server.join().unwrap();
    let gone = tokio::time::Instant::now();
    let mut status = bridge.link_status.clone();
    tokio::time::timeout(
        Duration::from_secs(5),
        status.wait_for(|s| s.state == LinkState::Lost),
    )
    .await
    .expect("loss not noticed")
    .unwrap();
    // Telemetry names what stopped.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let problems = bridge.telemetry_health.borrow().problems.clone();
    assert!(
        !problems.is_empty(),
        "no stale streams reported while the vehicle is gone"
    );
    println!(
        "while gone: {}",
        problems
            .iter()
            .map(|p| p.to_string())
            .collect::<Vec<_>>()
            .join("; ")
    );
    tokio::time::sleep(Duration::from_secs(5).saturating_sub(gone.elapsed())).await;

    // Back, rebooted, on the same port.
    let socket = std::net::UdpSocket::bind(addr).unwrap();
    let back = tokio::time::Instant::now();
    let (stop_tx, server) = spawn_embedded(vehicle, motor_count, socket);
    tokio::time::timeout(
        Duration::from_secs(5),
        status.wait_for(|s| s.state == LinkState::Connected),
    )
    .await
    .expect("not reconnected within 5 s of the vehicle's return")
    .unwrap();
    println!(
        "reconnected {:.2} s after the vehicle came back",
        back.elapsed().as_secs_f64()
    );
    // Drain what queued while away, then count fresh samples.
    while bridge.samples.try_recv().is_ok() {}
    let resumed = imu_in(&mut bridge, Duration::from_secs(2)).await;
    println!("{resumed} IMU samples in the 2 s after reconnecting");
    assert!(
        resumed > 200,
        "streams did not resume: {resumed} IMU samples in 2 s"
    );
    let s = bridge.link_status.borrow().clone();
    assert_eq!(s.losses, 1, "{s:?}");
    assert!(bridge.telemetry_health.borrow().problems.is_empty());

    bridge.telemetry_task.abort();
    bridge.link_task.abort();
    stop_tx.send(true).unwrap();
    server.join().unwrap();
}

/// Over a serial PTY: the embedded vehicle's UDP port is relayed byte for byte onto a PTY
/// master, as a USB-serial flight controller would present it, and the bridge opens the slave.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn starts_on_the_embedded_vehicle_over_a_serial_pty() {
    use std::io::{Read, Write};
    use std::os::fd::AsRawFd;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;

    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let vehicle = Vehicle::load(root.join("params/sitl-octa.toml")).unwrap();
    let requirements = VehicleRequirements::for_vehicle(&vehicle, "params/sitl-octa.toml", false);
    let motor_count = vehicle.motor_count();
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = socket.local_addr().unwrap();
    let (stop_tx, server) = spawn_embedded(vehicle, motor_count, socket);

    let dir = std::env::temp_dir().join(format!("nfft-embedded-pty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tty = dir.join("ttyFC");
    let mut pty = pty_support::open_pty(&tty);
    let stop = Arc::new(AtomicBool::new(false));
    let stop_relay = stop.clone();
    let relay = std::thread::spawn(move || {
        let udp = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        udp.set_read_timeout(Some(Duration::from_millis(1)))
            .unwrap();
        // SAFETY: plain fcntl on the master fd we own.
        unsafe {
            let fd = pty.master.as_raw_fd();
            let fl = libc::fcntl(fd, libc::F_GETFL);
            libc::fcntl(fd, libc::F_SETFL, fl | libc::O_NONBLOCK);
        }
        let mut buf = [0u8; 4096];
        let (mut up, mut down) = (0usize, 0usize);
        while !stop_relay.load(Ordering::SeqCst) {
            if let Ok(n) = pty.master.read(&mut buf) {
                if n > 0 {
                    up += n;
                    let _ = udp.send_to(&buf[..n], addr);
                }
            }
            if let Ok((n, _)) = udp.recv_from(&mut buf) {
                down += n;
                let _ = pty.master.write_all(&buf[..n]);
            }
        }
        (up, down)
    });

    let mut bridge = connect_and_check(StartupConfig {
        link: LinkConfig::new(format!("serial:{}:921600", tty.display()).parse().unwrap()),
        telemetry: TelemetryConfig::default(),
        requirements,
        connect_timeout: Duration::from_secs(5),
        sample_capacity: 4096,
    })
    .await
    .unwrap();
    assert_eq!(bridge.output.frame_class, 17);
    let mut imu = 0;
    let until = tokio::time::Instant::now() + Duration::from_secs(2);
    while let Ok(Some(s)) = tokio::time::timeout_at(until, bridge.samples.recv()).await {
        if matches!(s.data, SampleData::Imu(_)) {
            imu += 1;
        }
    }
    let health = bridge.telemetry_health.borrow().clone();
    assert_eq!(health.grants.len(), 5, "{health:?}");
    assert!(imu > 300, "{imu} IMU samples in 2 s over the PTY");
    let counters = bridge.link_status.borrow().counters;
    bridge.telemetry_task.abort();
    bridge.link_task.abort();
    stop.store(true, Ordering::SeqCst);
    let (up, down) = relay.join().unwrap();
    stop_tx.send(true).unwrap();
    server.join().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    println!("serial: {imu} IMU samples in 2 s; {up} bytes up, {down} down; {counters:?}");
    assert_eq!(
        counters.crc_errors + counters.garbage_bytes,
        0,
        "{counters:?}"
    );
}
