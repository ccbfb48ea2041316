//! Issue 21, start-up under load: with busy threads on every core from the start, `nfft run`
//! starts against `nfft sim` (the embedded vehicle behind its MAVLink endpoint), and when motor
//! 6 is failed in flight it identifies it. The real binaries throughout; this test is the
//! ground station (GUIDED, arm, take-off) and `nfft inject --sim` fails the motor.
//!
//! Nothing here is timed beyond generous deadlines that only turn a hang into a failure.

mod load_support;

use std::io::Read;
use std::process::{Child, Stdio};
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use load_support::{niced, BusyCores};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavConnection, MavHeader};

const NFFT: &str = env!("CARGO_BIN_EXE_nfft");
const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const GUIDED: f32 = 4.0;

struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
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

fn command(conn: &impl MavConnection<MavMessage>, cmd: MavCmd, params: [f32; 7]) {
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let [param1, param2, param3, param4, param5, param6, param7] = params;
    let _ = conn.send(
        &header,
        &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command: cmd,
            confirmation: 0,
            param1,
            param2,
            param3,
            param4,
            param5,
            param6,
            param7,
        }),
    );
}

fn heartbeat(conn: &impl MavConnection<MavMessage>) {
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let _ = conn.send(
        &header,
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }),
    );
}

/// Waits until `done` holds, sending a heartbeat (and `retry`) every second; false at `limit`.
fn wait_for(
    conn: &impl MavConnection<MavMessage>,
    limit: Duration,
    mut retry: impl FnMut(),
    done: impl Fn() -> bool,
) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if done() {
            return true;
        }
        heartbeat(conn);
        retry();
        std::thread::sleep(Duration::from_millis(1000));
    }
    done()
}

#[test]
fn run_starts_and_identifies_a_failure_with_every_core_busy() {
    // The load is on before anything starts: the bridge's start-up (the nominal allocation
    // included) happens on a busy machine. At most 3 minutes whatever happens below.
    let busy = BusyCores::start(4, Duration::from_secs(180));
    let port = 17000 + (std::process::id() % 500) as u16 * 2;
    let addr = format!("127.0.0.1:{port}");
    let _sim = Killed(
        niced(NFFT)
            .current_dir(ROOT)
            .args(["sim", "--listen", &addr, "--duration", "600"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(500));
    let csv = std::env::temp_dir().join(format!("nfft-load-startup-{}.csv", std::process::id()));
    let mut run = Killed(
        niced(NFFT)
            .current_dir(ROOT)
            .args([
                "run",
                "--connect",
                &format!("udpout:{addr}"),
                "--estimates-csv",
            ])
            .arg(&csv)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let stderr = Arc::new(Mutex::new(String::new()));
    let reader = {
        let mut pipe = run.0.stderr.take().unwrap();
        let stderr = stderr.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = pipe.read(&mut buf) {
                if n == 0 {
                    break;
                }
                stderr
                    .lock()
                    .unwrap()
                    .push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        })
    };
    let said = |what: &str| stderr.lock().unwrap().contains(what);

    let conn = Arc::new(mavlink::connect::<MavMessage>(&format!("udpout:{addr}")).unwrap());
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
    let minute = Duration::from_secs(60);
    let c = conn.as_ref();
    assert!(
        wait_for(c, minute, || {}, || heard.heartbeat.load(Ordering::Relaxed)),
        "no HEARTBEAT from nfft sim"
    );
    // The scripts load and Motors_dynamic initialises a few seconds after boot: arming is
    // refused until then, so both are retried.
    let armed = wait_for(
        c,
        minute,
        || {
            command(
                c,
                MavCmd::MAV_CMD_DO_SET_MODE,
                [1.0, GUIDED, 0., 0., 0., 0., 0.],
            );
            command(
                c,
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0., 0., 0., 0., 0., 0.],
            );
        },
        || heard.armed.load(Ordering::Relaxed),
    );
    assert!(
        armed,
        "the vehicle did not arm; nfft run said: {}",
        stderr.lock().unwrap()
    );
    command(
        c,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0., 0., 0., 0., 0., 0., 10.0],
    );
    let mut tries = 0;
    let up = wait_for(
        c,
        minute,
        || {
            tries += 1;
            if tries % 5 == 0 && heard.height_mm.load(Ordering::Relaxed) < 500 {
                command(
                    c,
                    MavCmd::MAV_CMD_NAV_TAKEOFF,
                    [0., 0., 0., 0., 0., 0., 10.0],
                );
            }
        },
        || heard.height_mm.load(Ordering::Relaxed) > 8_000,
    );
    assert!(
        up,
        "no climb to 8 m (height {} mm); nfft run said: {}",
        heard.height_mm.load(Ordering::Relaxed),
        stderr.lock().unwrap()
    );
    assert!(
        run.0.try_wait().unwrap().is_none(),
        "nfft run ended under load: {}",
        stderr.lock().unwrap()
    );

    let inject = niced(NFFT)
        .current_dir(ROOT)
        .args([
            "inject",
            "--connect",
            &format!("udpout:{addr}"),
            "--motor",
            "6",
        ])
        .args(["--duration", "3", "--sim"])
        .output()
        .unwrap();
    assert!(
        inject.status.success(),
        "nfft inject: {}",
        String::from_utf8_lossy(&inject.stderr)
    );
    let identified = wait_for(
        c,
        Duration::from_secs(30),
        || {},
        || said("motor 6 Identified"),
    );
    let still_loaded = busy.on();
    let rounds = busy.stop();

    // SIGINT: the bridge restores the nominal mixer and prints its summary.
    // SAFETY: kill only sends a signal to the child this test started.
    unsafe {
        libc::kill(run.0.id() as libc::pid_t, libc::SIGINT);
    }
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = run.0.try_wait().unwrap() {
            break Some(s);
        }
        if Instant::now() > deadline {
            break None;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let _ = reader.join();
    let text = stderr.lock().unwrap().clone();
    let summary = text
        .lines()
        .flat_map(|l| l.split('\r'))
        .find(|l| l.contains("nfft run: stopped"))
        .unwrap_or("")
        .to_string();
    eprintln!("load on until identification: {still_loaded} ({rounds} spin rounds)\n{summary}");
    assert!(identified, "motor 6 not identified; nfft run said: {text}");
    assert!(
        status.is_some_and(|s| s.success()),
        "nfft run did not stop cleanly: {text}"
    );
    assert!(summary.contains("allocation timeouts"), "{text}");

    // The estimate log carries the count as its last column.
    let log = std::fs::read_to_string(&csv).unwrap();
    let header = log.lines().next().unwrap();
    assert!(header.ends_with(",allocation_timeouts"), "{header}");
    let last: u64 = log
        .lines()
        .last()
        .and_then(|l| l.rsplit(',').next())
        .and_then(|v| v.parse().ok())
        .expect("a count on the last row");
    eprintln!("allocation solves out of budget in this flight: {last}");
    let _ = std::fs::remove_file(csv);
}
