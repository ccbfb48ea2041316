//! The fault campaign of issue 7 item 4, on the embedded bench: the simulated octocopter flying
//! the demo's scenario (motor 6 dead from about 16 s to 21 s of vehicle time) with the real Lua
//! scripts, the bridge (`nfft run`'s tasks) over loopback UDP MAVLink, and between them a
//! fault proxy that can drop, corrupt or thin out the traffic. Each test asserts what the
//! vehicle side measured (Lua's GCS texts and loaded tables, the ground truth) and what the
//! bridge reported.
//!
//! A "kill" shuts the bridge's runtime down in the background: every task dies at once and no
//! revert is sent, as when the process is killed.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavlinkReader, MavlinkVersion};
use nfft::cli::sim::{build_vehicle, SimArgs};
use nfft::demo::metrics::attitude_error_deg;
use nfft::demo::scenario::{Scenario, ScenarioConfig, TruthRow};
use nfft::estimate::config::EstimatorConfig;
use nfft::link::{LinkAddress, LinkConfig, VehicleRequirements};
use nfft::model::{FactorTable, Vehicle};
use nfft::run::bridge::{run_bridge_logged, BridgeConfig, BridgeReport};
use nfft::run::estimate_log::{self, EstimateLogConfig, EstimateLogRow, EstimateLogger};
use nfft::run::PipelineConfig;
use nfft::sitl::runner::{serve, RunnerConfig, RunnerStats, SimulatedAutopilot};
use nfft::sitl::SitlEndpoint;
use nfft::telemetry::TelemetryConfig;
use tokio::net::UdpSocket;
use tokio::sync::watch;

/// Simulated seconds per wall second: the uplink's heartbeat is paced in wall time (100 ms),
/// so the Lua watchdog (0.5 s of vehicle time) sees one every 0.2 s here; and a bridge's
/// start-up (about 2 s of wall time) must fit before the rectangle starts at 12 s.
const SPEEDUP: f64 = 2.0;
/// Vehicle time the flights end at: 5 s after the failure ends.
const END_S: f64 = 26.0;
/// The scenario's failure, vehicle time (checked against the truth in every test).
const ONSET_S: f64 = 16.0;
const FAILED_MOTOR: usize = 6;
/// NFFT_TIMEOUT, lua/nfft_mixer.lua's default.
const WATCHDOG_S: f64 = 0.4;
/// What lua/nfft_mixer.lua says when its watchdog reverts (not the bridge's own STATUSTEXT).
const RESTORED_TEXT: &str = "nominal mixer restored: no valid frame";

/// The bench flies one flight at a time: the machine's cores are shared.
static BENCH: Mutex<()> = Mutex::new(());

#[derive(Clone, Copy, Debug, PartialEq)]
enum Fault {
    None,
    /// TUNNEL frames (the Lua channel) lost in both directions.
    DropChannel,
    /// Each byte of a TUNNEL payload bridge → vehicle flipped with this probability; the
    /// MAVLink frame is re-encoded with a good CRC, so only the channel's own CRC can catch it.
    CorruptChannel(f64),
    /// Every other message of each telemetry stream vehicle → bridge dropped.
    HalveTelemetry,
}

/// What the vehicle side hands back after the flight.
struct VehicleOutcome {
    truth: Vec<TruthRow>,
    onset_us: Option<u64>,
    /// (vehicle time s, text) of the Lua scripts' GCS messages.
    texts: Vec<(f64, String)>,
    /// Every distinct table `Motors_dynamic:load_factors` got.
    loaded: Vec<FactorTable>,
}

struct Sim {
    port: u16,
    stats: watch::Receiver<RunnerStats>,
    stop: watch::Sender<bool>,
    thread: std::thread::JoinHandle<VehicleOutcome>,
}

fn sim_args() -> SimArgs {
    SimArgs {
        vehicle: PathBuf::from("params/octocopter.toml"),
        parm_files: vec![PathBuf::from("params/sitl-octa.parm")],
        scripts: PathBuf::from("lua"),
        listen: "127.0.0.1:0".parse().unwrap(),
        speedup: SPEEDUP,
        seed: 1,
        wind: None,
        gusts: 0.0,
        duration: None,
        sysid: 1,
        peer_timeout_s: 5.0,
    }
}

/// The table lua/nfft_mixer.lua loads by itself at boot (NFFT_FRAME), and on a watchdog trip.
fn lua_nominal_table() -> FactorTable {
    let mut v = build_vehicle(&sim_args()).unwrap();
    for _ in 0..(0.5 / v.dt_s()) as usize {
        v.step();
    }
    let table = v.host().state().motors.table();
    table.expect("the mixer script set up Motors_dynamic")
}

fn start_sim() -> Sim {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    socket.set_nonblocking(true).unwrap();
    let port = socket.local_addr().unwrap().port();
    let (stop_tx, stop_rx) = watch::channel(false);
    let (stats_tx, stats_rx) = watch::channel(RunnerStats::default());
    let thread = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let vehicle = build_vehicle(&sim_args()).unwrap();
            vehicle.host().state_mut().motors.distinct_loads = Some(Default::default());
            let motors = vehicle.sim().vehicle().motor_count();
            let scenario = Scenario::new(vehicle, ScenarioConfig::default());
            let socket = UdpSocket::from_std(socket).unwrap();
            let cfg = RunnerConfig {
                speedup: SPEEDUP,
                ..RunnerConfig::default()
            };
            let (s, _) = serve(
                scenario,
                SitlEndpoint::new(1, motors),
                socket,
                cfg,
                stop_rx,
                Some(stats_tx),
                Some(END_S),
            )
            .await;
            let state = s.vehicle.host().state();
            let n = state.motors.added.len();
            let loaded = state
                .motors
                .distinct_loads
                .iter()
                .flatten()
                .filter_map(|bits| {
                    let rows: Vec<nfft::model::MotorFactors> = (0..n)
                        .map(|i| {
                            let v = |k: usize| f32::from_bits(bits[i * 4 + k]);
                            nfft::model::MotorFactors {
                                throttle: v(0),
                                roll: v(1),
                                pitch: v(2),
                                yaw: v(3),
                            }
                        })
                        .collect();
                    FactorTable::new(&rows)
                })
                .collect();
            let texts = state
                .gcs
                .iter()
                .map(|t| (t.time_ms as f64 / 1000.0, t.text.clone()))
                .collect();
            drop(state);
            VehicleOutcome {
                truth: s.truth,
                onset_us: s.onset_us,
                texts,
                loaded,
            }
        })
    });
    Sim {
        port,
        stats: stats_rx,
        stop: stop_tx,
        thread,
    }
}

impl Sim {
    fn time_s(&self) -> f64 {
        self.stats.borrow().sim_time_s
    }

    /// Blocks until the vehicle's clock reaches `t_s` (bounded in wall time).
    fn wait_until(&self, t_s: f64) {
        let deadline = Instant::now() + Duration::from_secs_f64(t_s / SPEEDUP * 3.0 + 20.0);
        while self.time_s() < t_s && !self.thread.is_finished() {
            assert!(
                Instant::now() < deadline,
                "the bench stalled at {} s",
                self.time_s()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn finish(self) -> VehicleOutcome {
        self.wait_until(END_S);
        let _ = self.stop.send(true);
        self.thread.join().expect("the simulator thread panicked")
    }
}

/// A UDP relay bridge ↔ vehicle whose fault can be changed while it runs.
struct Proxy {
    port: u16,
    fault: watch::Sender<Fault>,
    _rt: tokio::runtime::Runtime,
}

fn start_proxy(vehicle_port: u16) -> Proxy {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let socket = rt.block_on(UdpSocket::bind("127.0.0.1:0")).unwrap();
    let port = socket.local_addr().unwrap().port();
    let (fault_tx, fault_rx) = watch::channel(Fault::None);
    let vehicle: SocketAddr = format!("127.0.0.1:{vehicle_port}").parse().unwrap();
    rt.spawn(relay(socket, vehicle, fault_rx));
    Proxy {
        port,
        fault: fault_tx,
        _rt: rt,
    }
}

/// A deterministic byte-flipper (no dependency for one LCG).
struct Flipper(u64);

impl Flipper {
    fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

async fn relay(socket: UdpSocket, vehicle: SocketAddr, fault: watch::Receiver<Fault>) {
    let mut buf = vec![0u8; 4096];
    let mut bridge: Option<SocketAddr> = None;
    let mut flipper = Flipper(7);
    let mut parity = [false; 512];
    loop {
        let Ok((n, from)) = socket.recv_from(&mut buf).await else {
            continue;
        };
        let from_vehicle = from == vehicle;
        if !from_vehicle {
            bridge = Some(from);
        }
        let Some(to) = (if from_vehicle { bridge } else { Some(vehicle) }) else {
            continue;
        };
        let f = *fault.borrow();
        let mut reader = MavlinkReader::new(&buf[..n]);
        let Ok((header, mut msg)) = reader.read_any_message::<MavMessage>() else {
            let _ = socket.send_to(&buf[..n], to).await;
            continue;
        };
        let is_tunnel = matches!(msg, MavMessage::TUNNEL(_));
        match (f, &mut msg) {
            (Fault::DropChannel, _) if is_tunnel => continue,
            (Fault::CorruptChannel(p), MavMessage::TUNNEL(t)) if !from_vehicle => {
                let len = usize::from(t.payload_length).min(t.payload.len());
                for b in &mut t.payload[..len] {
                    if flipper.uniform() < p {
                        *b ^= 1 << (flipper.uniform() * 8.0) as u8;
                    }
                }
            }
            (Fault::HalveTelemetry, m) if from_vehicle && !is_tunnel => {
                let id = mavlink::Message::message_id(m) as usize % parity.len();
                parity[id] = !parity[id];
                if parity[id] {
                    continue;
                }
            }
            _ => {}
        }
        let mut wire = Vec::with_capacity(300);
        if mavlink::write_versioned_msg(&mut wire, MavlinkVersion::V2, header, &msg).is_ok() {
            let _ = socket.send_to(&wire, to).await;
        }
    }
}

/// One bridge process: its own runtime, so that killing it kills every task at once.
struct Bridge {
    rt: tokio::runtime::Runtime,
    task: tokio::task::JoinHandle<anyhow::Result<BridgeReport>>,
    log: tokio::task::JoinHandle<
        Result<estimate_log::EstimateLogSummary, estimate_log::EstimateLogError>,
    >,
    report: watch::Receiver<BridgeReport>,
    stop: watch::Sender<bool>,
}

fn start_bridge(proxy_port: u16) -> Bridge {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let vehicle = Vehicle::load("params/octocopter.toml").unwrap();
    let address: LinkAddress = format!("udpout:127.0.0.1:{proxy_port}").parse().unwrap();
    let requirements = VehicleRequirements::for_vehicle(&vehicle, "params/octocopter.toml", false);
    let motors = vehicle.motor_count();
    let mut estimator = EstimatorConfig::default();
    // As in the demo: identification from the aircraft's response alone.
    estimator.rpm.enabled = false;
    let cfg = BridgeConfig {
        link: LinkConfig::new(address),
        telemetry: TelemetryConfig::default(),
        vehicle,
        estimator,
        pipeline: PipelineConfig::default(),
        uplink: Default::default(),
        shadow: false,
        requirements,
        ready_timeout: Some(nfft::run::bridge::DEFAULT_READY_TIMEOUT),
    };
    let (stop_tx, stop_rx) = watch::channel(false);
    let (report_tx, report_rx) = watch::channel(BridgeReport::default());
    let (task, log) = rt.block_on(async {
        let (handle, logger) = EstimateLogger::new(EstimateLogConfig {
            csv_path: None,
            keep_rows: true,
            ..EstimateLogConfig::csv("", motors)
        })
        .unwrap();
        let log = logger.spawn();
        let task = tokio::spawn(run_bridge_logged(cfg, Some(handle), stop_rx, report_tx));
        (task, log)
    });
    Bridge {
        rt,
        task,
        log,
        report: report_rx,
        stop: stop_tx,
    }
}

impl Bridge {
    fn report(&self) -> BridgeReport {
        self.report.borrow().clone()
    }

    /// SIGKILL: no revert, no goodbye; the runtime's tasks are dropped where they stand.
    fn kill(self) -> BridgeReport {
        let r = self.report();
        self.rt.shutdown_background();
        r
    }

    /// Ctrl-C: the bridge restores the nominal mixer and returns its report and its log.
    fn stop(self) -> (BridgeReport, Vec<EstimateLogRow>) {
        let _ = self.stop.send(true);
        let report = self
            .rt
            .block_on(self.task)
            .expect("bridge task")
            .expect("bridge result");
        let rows = self
            .rt
            .block_on(estimate_log::finish(self.log))
            .map(|s| s.rows)
            .unwrap_or_default();
        (report, rows)
    }
}

fn peak_attitude_error_deg(truth: &[TruthRow], from_s: f64, to_s: f64) -> f64 {
    truth
        .iter()
        .filter(|r| {
            let t = r.time_us as f64 * 1e-6;
            t >= from_s && t <= to_s
        })
        .map(|r| {
            let (a, b, c) = attitude_error_deg(r);
            a.abs().max(b.abs()).max(c.abs())
        })
        .fold(0.0, f64::max)
}

/// Armed, airborne and upright at the end of the flight.
fn assert_still_flying(out: &VehicleOutcome, label: &str) {
    let last = out.truth.last().expect("truth recorded");
    let t = last.time_us as f64 * 1e-6;
    let altitude = -last.position_ned_m.z;
    eprintln!("{label}: last truth row at {t:.2} s, {altitude:.2} m");
    assert!(
        t > END_S - 0.5,
        "{label}: truth ends at {t} s (disarmed?) at {altitude} m, {} rows",
        out.truth.len()
    );
    assert!(
        altitude > 7.0 && altitude < 13.0,
        "{label}: altitude {altitude} m at the end"
    );
    let worst = peak_attitude_error_deg(&out.truth, 0.0, END_S);
    assert!(worst < 45.0, "{label}: attitude error reached {worst}°");
}

fn onset_s(out: &VehicleOutcome) -> f64 {
    let t = out.onset_us.expect("the failure happened") as f64 * 1e-6;
    assert!(
        (t - ONSET_S).abs() < 0.5,
        "onset at {t} s, the schedule assumes {ONSET_S} s"
    );
    t
}

fn restores_after(out: &VehicleOutcome, t_s: f64) -> Vec<f64> {
    out.texts
        .iter()
        .filter(|(t, text)| *t >= t_s && text.contains(RESTORED_TEXT))
        .map(|(t, _)| *t)
        .collect()
}

fn close(a: &FactorTable, b: &FactorTable) -> bool {
    a.len() == b.len()
        && a.rows().iter().zip(b.rows()).all(|(x, y)| {
            (x.throttle - y.throttle).abs() < 1e-4
                && (x.roll - y.roll).abs() < 1e-4
                && (x.pitch - y.pitch).abs() < 1e-4
                && (x.yaw - y.yaw).abs() < 1e-4
        })
}

#[test]
fn killing_the_bridge_mid_flight_trips_the_lua_watchdog_and_the_vehicle_flies_on() {
    let _bench = BENCH.lock().unwrap_or_else(|e| e.into_inner());
    let sim = start_sim();
    let proxy = start_proxy(sim.port);
    let bridge = start_bridge(proxy.port);
    // Killed with the failure mixer in place, 1.5 s into the failure.
    sim.wait_until(ONSET_S + 1.5);
    let before = bridge.report();
    let killed_s = sim.time_s();
    bridge.kill();
    let out = sim.finish();
    let onset = onset_s(&out);
    assert!(
        before.applied.iter().any(|a| !a.nominal),
        "the failure mixer was not applied before the kill"
    );
    assert!(
        restores_after(&out, 0.0)
            .iter()
            .all(|&t| t >= killed_s - 0.05),
        "the watchdog tripped before the kill: {:?}",
        out.texts
    );
    let restored = restores_after(&out, killed_s - 0.05);
    let delay = restored
        .first()
        .expect("the watchdog restored the nominal mixer")
        - killed_s;
    eprintln!(
        "kill at {killed_s:.2} s (onset {onset:.2} s): nominal mixer restored {delay:.3} s later"
    );
    assert!(
        delay <= WATCHDOG_S + 0.1,
        "restored {delay:.3} s after the kill (watchdog {WATCHDOG_S} s)"
    );
    assert_still_flying(&out, "after the kill");
}

#[test]
fn a_restarted_bridge_takes_over_without_a_transient_larger_than_the_failures() {
    let _bench = BENCH.lock().unwrap_or_else(|e| e.into_inner());
    let sim = start_sim();
    let proxy = start_proxy(sim.port);
    let first = start_bridge(proxy.port);
    // Climbing (take-off at 1 s), once the first bridge estimates: kill, then a new bridge
    // process, which has to connect, pass the pre-flight checks and estimate again.
    let deadline = Instant::now() + Duration::from_secs(20);
    while first.report().estimates == 0 {
        assert!(
            Instant::now() < deadline,
            "the first bridge never estimated"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    sim.wait_until(sim.time_s() + 0.5);
    let first_estimates = first.kill().estimates;
    let restarted_s = sim.time_s();
    let second = start_bridge(proxy.port);
    let deadline = Instant::now() + Duration::from_secs(20);
    while second.report().estimates == 0 {
        assert!(
            Instant::now() < deadline,
            "the restarted bridge never estimated"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let estimating_s = sim.time_s();
    assert!(first_estimates > 0, "the first bridge never estimated");
    assert!(
        estimating_s < ONSET_S - 1.0,
        "the restart took until {estimating_s} s"
    );
    sim.wait_until(ONSET_S + 3.0);
    let (report, _) = second.stop();
    let out = sim.finish();
    let onset = onset_s(&out);
    let iso = report
        .isolations
        .iter()
        .find(|i| i.motor == FAILED_MOTOR && i.time_boot_ms as f64 / 1000.0 >= onset)
        .map(|i| i.time_boot_ms as f64 / 1000.0 - onset)
        .expect("the restarted bridge isolated the failed motor");
    assert!(iso <= 0.5, "isolation {iso:.3} s after the restart");
    assert!(
        report.applied.iter().any(|a| !a.nominal),
        "the restarted bridge's failure mixer was not acked"
    );
    // The takeover: from the restart to 1 s after the new bridge estimates (and acts) again,
    // which ends before the rectangle's first acceleration at 12 s; the failure: its 5 s.
    let takeover_end = estimating_s + 1.0;
    assert!(
        takeover_end < 12.0,
        "the takeover ran into the rectangle ({takeover_end} s)"
    );
    let takeover = peak_attitude_error_deg(&out.truth, restarted_s, takeover_end);
    let failure = peak_attitude_error_deg(&out.truth, onset, onset + 5.0);
    eprintln!(
        "restart at {restarted_s:.2} s, estimating again at {estimating_s:.2} s: takeover peak {takeover:.2}°, failure peak {failure:.2}°, isolation {iso:.3} s"
    );
    assert!(
        takeover < failure,
        "takeover {takeover:.2}° vs failure {failure:.2}°"
    );
    assert_still_flying(&out, "after the restart");
}

#[test]
fn a_2_s_channel_outage_reverts_to_nominal_and_the_failure_mixer_returns_after_it() {
    let _bench = BENCH.lock().unwrap_or_else(|e| e.into_inner());
    let sim = start_sim();
    let proxy = start_proxy(sim.port);
    let bridge = start_bridge(proxy.port);
    sim.wait_until(ONSET_S + 1.0);
    let drop_s = sim.time_s();
    proxy.fault.send_replace(Fault::DropChannel);
    sim.wait_until(drop_s + 2.0);
    let back_s = sim.time_s();
    let acks_at_return = bridge.report().uplink.acks_applied;
    proxy.fault.send_replace(Fault::None);
    sim.wait_until(ONSET_S + 4.5);
    let (report, _) = bridge.stop();
    let out = sim.finish();
    onset_s(&out);
    let restored = restores_after(&out, drop_s);
    let delay = restored
        .first()
        .expect("the watchdog tripped during the outage")
        - drop_s;
    assert!(
        delay <= WATCHDOG_S + 0.1,
        "restored {delay:.3} s into the outage"
    );
    // After the outage the bridge's frames are acked again, and the failure mixer is back:
    // the last mixer the script acked before the failure ended is not the nominal one.
    let reapplied = report
        .applied
        .iter()
        .find(|a| a.time_boot_ms as f64 / 1000.0 >= back_s && !a.nominal)
        .map(|a| a.time_boot_ms as f64 / 1000.0 - back_s);
    eprintln!(
        "outage {drop_s:.2}–{back_s:.2} s: watchdog after {delay:.3} s; failure mixer acked again {reapplied:?} s after; acks {acks_at_return} -> {}",
        report.uplink.acks_applied
    );
    assert!(report.uplink.acks_applied > acks_at_return);
    let reapplied = reapplied.expect("the failure mixer was applied again after the outage");
    assert!(
        reapplied < 1.0,
        "failure mixer back {reapplied:.3} s after the outage"
    );
    assert_still_flying(&out, "after the outage");
}

#[test]
fn one_percent_corrupt_channel_bytes_are_caught_and_no_bad_table_is_applied() {
    let _bench = BENCH.lock().unwrap_or_else(|e| e.into_inner());
    let sim = start_sim();
    let proxy = start_proxy(sim.port);
    let bridge = start_bridge(proxy.port);
    sim.wait_until(ONSET_S - 4.0);
    proxy.fault.send_replace(Fault::CorruptChannel(0.01));
    sim.wait_until(END_S - 1.0);
    let (report, rows) = bridge.stop();
    let out = sim.finish();
    onset_s(&out);
    let health = report
        .uplink
        .remote_health
        .expect("the script reported its health");
    eprintln!(
        "corruption: Lua health {health:?}; bridge saw {} applied, {} rejected; {} distinct tables loaded",
        report.uplink.acks_applied,
        report.uplink.acks_rejected,
        out.loaded.len()
    );
    assert!(
        health.frames_bad > 0,
        "no corrupt frame was caught: {health:?}"
    );
    // Every table the script ever loaded is the vehicle's nominal one or one the bridge
    // computed (as the channel quantises it): nothing corrupt got through.
    let nominal = rows.first().and_then(|r| r.table).expect("estimate log");
    let mut sent: Vec<FactorTable> = vec![
        lua_nominal_table(),
        nfft::channel::uplink::quantised(&nominal),
        nominal,
    ];
    sent.extend(
        rows.iter()
            .filter_map(|r| r.table)
            .map(|t| nfft::channel::uplink::quantised(&t)),
    );
    for table in &out.loaded {
        assert!(
            sent.iter().any(|s| close(s, table)),
            "a table the bridge never sent was loaded: {table:?}"
        );
    }
    assert!(
        report.applied.iter().any(|a| !a.nominal),
        "the failure mixer never got through the corruption"
    );
    assert_still_flying(&out, "with a corrupt channel");
}

#[test]
fn half_rate_telemetry_is_reported_and_the_failure_is_still_isolated() {
    let _bench = BENCH.lock().unwrap_or_else(|e| e.into_inner());
    let sim = start_sim();
    let proxy = start_proxy(sim.port);
    let bridge = start_bridge(proxy.port);
    sim.wait_until(ONSET_S - 4.0);
    assert!(
        bridge.report().telemetry.slow_streams.is_empty(),
        "slow before the cut"
    );
    proxy.fault.send_replace(Fault::HalveTelemetry);
    sim.wait_until(ONSET_S - 1.0);
    let slow = bridge.report().telemetry.slow_streams;
    sim.wait_until(ONSET_S + 3.0);
    let (report, _) = bridge.stop();
    let out = sim.finish();
    let onset = onset_s(&out);
    let names: Vec<String> = slow.iter().map(|s| s.to_string()).collect();
    let iso = report
        .isolations
        .iter()
        .find(|i| i.motor == FAILED_MOTOR && i.time_boot_ms as f64 / 1000.0 >= onset)
        .map(|i| i.time_boot_ms as f64 / 1000.0 - onset);
    eprintln!(
        "half-rate telemetry: reported {names:?}; isolation {iso:?} s; events {:?}",
        report.events
    );
    // Says so: the IMU stream (what the estimator runs on) is reported at about half its rate.
    let imu = slow
        .iter()
        .find(|s| s.message_name == "HIGHRES_IMU")
        .expect("the IMU rate drop was reported");
    let ratio = imu.measured_hz / imu.granted_hz;
    assert!((0.4..0.6).contains(&ratio), "IMU at {ratio:.2} of its rate");
    // Degrades gracefully: the right motor, still isolated, and no other motor blamed.
    let iso = iso.expect("the failed motor was isolated on half-rate telemetry");
    assert!(iso <= 1.0, "isolation {iso:.3} s on half-rate telemetry");
    assert!(report.events.iter().all(|e| e.motor == FAILED_MOTOR));
    assert_still_flying(&out, "on half-rate telemetry");
}
