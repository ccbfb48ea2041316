//! The real binaries for the readiness tests: `nfft sim` (the embedded vehicle behind its
//! MAVLink endpoint, the real lua/ scripts inside), `nfft run` with its stderr captured, and a
//! ground station that flies GUIDED so a failure injected with `nfft inject --sim` can be
//! identified.
#![allow(dead_code)]

use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavConnection, MavHeader};

pub const NFFT: &str = env!("CARGO_BIN_EXE_nfft");
pub const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const GUIDED: f32 = 4.0;

/// A UDP port for this test binary's vehicle, spread by process id so parallel runs differ.
pub fn port(offset: u16) -> u16 {
    19000 + (std::process::id() % 400) as u16 * 4 + offset
}

pub struct Sim(Child);

impl Sim {
    pub fn start(port: u16) -> Sim {
        Sim::with_args(port, &[])
    }

    /// With more of `nfft sim`'s options (`--speedup`, `--vehicle`).
    pub fn with_args(port: u16, extra: &[&str]) -> Sim {
        Sim(Command::new(NFFT)
            .current_dir(ROOT)
            .args([
                "sim",
                "--listen",
                &format!("127.0.0.1:{port}"),
                "--duration",
                "600",
            ])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("cannot start nfft sim"))
    }

    /// SIGKILL: the vehicle is gone as a flight controller losing power is.
    pub fn kill(mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `nfft run` (or any other subcommand, `Run::nfft`) with everything it prints kept.
pub struct Run {
    child: Child,
    output: Arc<Mutex<String>>,
    reader: Option<JoinHandle<()>>,
    pub started: Instant,
}

impl Run {
    pub fn start(args: &[&str]) -> Run {
        Run::nfft(&[&["run"], args].concat())
    }

    /// `nfft ARGS...`: the subcommand first.
    pub fn nfft(args: &[&str]) -> Run {
        let started = Instant::now();
        let mut child = Command::new(NFFT)
            .current_dir(ROOT)
            .args(args)
            .env("RUST_BACKTRACE", "0")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("cannot start nfft run");
        let output = Arc::new(Mutex::new(String::new()));
        let mut pipe = child.stderr.take().unwrap();
        let sink = output.clone();
        let reader = std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = pipe.read(&mut buf) {
                if n == 0 {
                    break;
                }
                sink.lock()
                    .unwrap()
                    .push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        });
        Run {
            child,
            output,
            reader: Some(reader),
            started,
        }
    }

    pub fn output(&self) -> String {
        self.output.lock().unwrap().clone()
    }

    pub fn said(&self, what: &str) -> bool {
        self.output.lock().unwrap().contains(what)
    }

    pub fn count(&self, what: &str) -> usize {
        self.output.lock().unwrap().matches(what).count()
    }

    /// The exit status once it ended, waiting at most `limit`.
    pub fn exited_within(&mut self, limit: Duration) -> Option<std::process::ExitStatus> {
        let until = Instant::now() + limit;
        loop {
            if let Ok(Some(s)) = self.child.try_wait() {
                if let Some(r) = self.reader.take() {
                    let _ = r.join();
                }
                return Some(s);
            }
            if Instant::now() > until {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn running(&mut self) -> bool {
        self.child.try_wait().ok().flatten().is_none()
    }

    /// Waits until its output contains `what`; false at `limit`.
    pub fn wait_said(&self, what: &str, limit: Duration) -> bool {
        let until = Instant::now() + limit;
        while Instant::now() < until {
            if self.said(what) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        self.said(what)
    }

    /// SIGINT, as a terminal's Ctrl-C or systemd's stop would; the exit status.
    pub fn interrupt(&mut self) -> Option<std::process::ExitStatus> {
        // SAFETY: kill only sends a signal to the child this test started.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGINT);
        }
        self.exited_within(Duration::from_secs(20))
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// What the ground station has heard from the autopilot.
#[derive(Default)]
struct Heard {
    heartbeat: AtomicBool,
    armed: AtomicBool,
    /// Height above the start, mm (LOCAL_POSITION_NED, streamed because the bridge asked).
    height_mm: AtomicI64,
}

/// A ground station on the vehicle's UDP port (the same socket across the vehicle's restarts,
/// as a GCS keeps its link open while the flight controller reboots).
pub struct Gcs {
    conn: Arc<dyn MavConnection<MavMessage> + Sync + Send>,
    heard: Arc<Heard>,
    port: u16,
}

impl Gcs {
    pub fn connect(port: u16) -> Gcs {
        let conn: Arc<dyn MavConnection<MavMessage> + Sync + Send> =
            Arc::new(mavlink::connect::<MavMessage>(&format!("udpout:127.0.0.1:{port}")).unwrap());
        let heard = Arc::new(Heard::default());
        {
            let (conn, heard) = (conn.clone(), heard.clone());
            std::thread::spawn(move || {
                while let Ok((h, msg)) = conn.recv() {
                    if h.system_id != 1 || h.component_id != 1 {
                        continue;
                    }
                    match msg {
                        MavMessage::HEARTBEAT(hb) => {
                            heard.heartbeat.store(true, Ordering::Relaxed);
                            let armed = hb
                                .base_mode
                                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                            heard.armed.store(armed, Ordering::Relaxed);
                        }
                        MavMessage::LOCAL_POSITION_NED(p) => {
                            heard
                                .height_mm
                                .store((-p.z * 1000.0) as i64, Ordering::Relaxed);
                        }
                        _ => {}
                    }
                }
            });
        }
        Gcs { conn, heard, port }
    }

    fn send(&self, msg: &MavMessage) {
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        let _ = self.conn.send(&header, msg);
    }

    fn command(&self, command: MavCmd, params: [f32; 7]) {
        let [param1, param2, param3, param4, param5, param6, param7] = params;
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command,
            confirmation: 0,
            param1,
            param2,
            param3,
            param4,
            param5,
            param6,
            param7,
        }));
    }

    fn heartbeat(&self) {
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }));
    }

    /// Waits until `done` holds, sending a heartbeat (and `retry`) every second; false at `limit`.
    fn wait_for(&self, limit: Duration, mut retry: impl FnMut(), done: impl Fn() -> bool) -> bool {
        let start = Instant::now();
        while start.elapsed() < limit {
            if done() {
                return true;
            }
            self.heartbeat();
            retry();
            std::thread::sleep(Duration::from_millis(1000));
        }
        done()
    }

    /// GUIDED, armed, 10 m up: the flight in which a failure is injected. Panics (with what
    /// `run` said) when the vehicle does not get there.
    pub fn take_off(&self, run: &Run) {
        let minute = Duration::from_secs(60);
        let heard = &self.heard;
        assert!(
            self.wait_for(minute, || {}, || heard.heartbeat.load(Ordering::Relaxed)),
            "no HEARTBEAT from nfft sim"
        );
        // Arming is refused until the scripts and Motors_dynamic are up: retried.
        let armed = self.wait_for(
            minute,
            || {
                self.command(
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    [1.0, GUIDED, 0., 0., 0., 0., 0.],
                );
                self.command(
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [1.0, 0., 0., 0., 0., 0., 0.],
                );
            },
            || heard.armed.load(Ordering::Relaxed),
        );
        assert!(
            armed,
            "the vehicle did not arm; nfft run said:\n{}",
            run.output()
        );
        let mut tries = 0;
        let up = self.wait_for(
            minute,
            || {
                if tries % 5 == 0 && heard.height_mm.load(Ordering::Relaxed) < 500 {
                    self.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 10.0]);
                }
                tries += 1;
            },
            || heard.height_mm.load(Ordering::Relaxed) > 8_000,
        );
        assert!(
            up,
            "no climb to 8 m (height {} mm); nfft run said:\n{}",
            heard.height_mm.load(Ordering::Relaxed),
            run.output()
        );
    }

    /// Fails motor 6 for 3 s through SITL's SIM_ENGINE_* (`nfft inject --sim`), then waits for
    /// `run` to identify it and for the vehicle to ack the failure mixer.
    pub fn fail_motor_6_and_see_it_handled(&self, run: &Run) {
        let before_identified = run.count("motor 6 Identified");
        let before_acked = run.count("the vehicle acked the failure mixer");
        let inject = Command::new(NFFT)
            .current_dir(ROOT)
            .args([
                "inject",
                "--connect",
                &format!("udpout:127.0.0.1:{}", self.port),
            ])
            .args(["--motor", "6", "--duration", "3", "--sim"])
            .output()
            .unwrap();
        assert!(
            inject.status.success(),
            "nfft inject: {}",
            String::from_utf8_lossy(&inject.stderr)
        );
        let handled = self.wait_for(
            Duration::from_secs(30),
            || {},
            || {
                run.count("motor 6 Identified") > before_identified
                    && run.count("the vehicle acked the failure mixer") > before_acked
            },
        );
        assert!(
            handled,
            "motor 6 not identified, or its mixer not acked; nfft run said:\n{}",
            run.output()
        );
    }
}

/// Seconds after the bridge started at which it said `what` (its notes carry no stamp; the
/// test polls, so this is the poll's time).
pub fn when_said(run: &Run, what: &str, limit: Duration) -> Option<f64> {
    run.wait_said(what, limit)
        .then(|| run.started.elapsed().as_secs_f64())
}

/// A UDP relay between the bridge and the vehicle that can be cut both ways, as a radio or a
/// cable that drops: the vehicle keeps flying and its scripts keep running meanwhile.
pub struct Relay {
    cut: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    pub port: u16,
}

impl Relay {
    pub fn start(vehicle_port: u16) -> Relay {
        let front = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let back = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        back.connect(("127.0.0.1", vehicle_port)).unwrap();
        let timeout = Some(Duration::from_millis(50));
        front.set_read_timeout(timeout).unwrap();
        back.set_read_timeout(timeout).unwrap();
        let port = front.local_addr().unwrap().port();
        let cut = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let peer: Arc<Mutex<Option<std::net::SocketAddr>>> = Arc::new(Mutex::new(None));
        {
            let (front, back) = (front.try_clone().unwrap(), back.try_clone().unwrap());
            let (cut, stop, peer) = (cut.clone(), stop.clone(), peer.clone());
            std::thread::spawn(move || {
                let mut buf = [0u8; 4096];
                while !stop.load(Ordering::Relaxed) {
                    if let Ok((n, from)) = front.recv_from(&mut buf) {
                        *peer.lock().unwrap() = Some(from);
                        if !cut.load(Ordering::Relaxed) {
                            let _ = back.send(&buf[..n]);
                        }
                    }
                }
            });
        }
        {
            let (cut, stop) = (cut.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut buf = [0u8; 4096];
                while !stop.load(Ordering::Relaxed) {
                    if let Ok(n) = back.recv(&mut buf) {
                        let to = *peer.lock().unwrap();
                        if let (Some(to), false) = (to, cut.load(Ordering::Relaxed)) {
                            let _ = front.send_to(&buf[..n], to);
                        }
                    }
                }
            });
        }
        Relay { cut, stop, port }
    }

    pub fn cut(&self, cut: bool) {
        self.cut.store(cut, Ordering::Relaxed);
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

impl Gcs {
    /// Fails motor 6 for `duration_s` through SITL's SIM_ENGINE_* (`nfft inject --sim`, which
    /// returns once the failure is set and restores the motor by itself).
    pub fn fail_motor_6_for(&self, duration_s: u32) -> std::process::Child {
        Command::new(NFFT)
            .current_dir(ROOT)
            .args([
                "inject",
                "--connect",
                &format!("udpout:127.0.0.1:{}", self.port),
            ])
            .args([
                "--motor",
                "6",
                "--duration",
                &duration_s.to_string(),
                "--sim",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    }
}
