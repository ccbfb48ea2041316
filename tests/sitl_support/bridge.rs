//! The real `nfft run` binary against a SITL's SERIAL1, with its logs in the test's directory.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use super::sitl::{repo, Sitl};

/// An identification line of `nfft run`'s stderr: the bridge's own vehicle-time stamp.
#[derive(Clone, Debug, PartialEq)]
pub struct BridgeEvent {
    pub t_ms: u64,
    pub motor: usize,
    pub identified: bool,
}

pub struct Bridge {
    child: Option<Child>,
    output: Arc<Mutex<String>>,
    reader: Option<JoinHandle<()>>,
    pub tlog: PathBuf,
    pub estimates: PathBuf,
}

/// The estimator's defaults with ESC rpm ignored: the tests prove identification from the
/// vehicle's response alone, although the shipped .parm makes SITL report rpm.
pub fn no_rpm_estimator(dir: &Path) -> PathBuf {
    let p = dir.join("estimator-no-rpm.toml");
    std::fs::write(&p, "[rpm]\nenabled = false\n").unwrap();
    p
}

/// As [`no_rpm_estimator`], with `[on_uncontrollable] action = "parachute"`.
pub fn parachute_estimator(dir: &Path) -> PathBuf {
    let p = dir.join("estimator-parachute.toml");
    std::fs::write(
        &p,
        "[rpm]\nenabled = false\n\n[on_uncontrollable]\naction = \"parachute\"\n",
    )
    .unwrap();
    p
}

impl Bridge {
    pub fn start(sitl: &Sitl, name: &str) -> Bridge {
        Bridge::start_on(sitl, name, &sitl.companion_connect())
    }

    /// As [`Bridge::start`], connected to `connect` (e.g. a MAVProxy output) instead of SERIAL1.
    pub fn start_on(sitl: &Sitl, name: &str, connect: &str) -> Bridge {
        Bridge::start_for(sitl, name, connect, "params/sitl-octa.toml")
    }

    /// As [`Bridge::start_on`], for the vehicle file `vehicle` (relative to the checkout).
    pub fn start_for(sitl: &Sitl, name: &str, connect: &str, vehicle: &str) -> Bridge {
        Bridge::start_for_with(sitl, name, connect, vehicle, &no_rpm_estimator(&sitl.dir))
    }

    /// As [`Bridge::start_for`], with the estimator configuration `estimator`.
    pub fn start_for_with(
        sitl: &Sitl,
        name: &str,
        connect: &str,
        vehicle: &str,
        estimator: &Path,
    ) -> Bridge {
        let tlog = sitl.dir.join(format!("{name}.tlog"));
        let estimates = sitl.dir.join(format!("{name}-estimates.csv"));
        let mut child = Command::new(env!("CARGO_BIN_EXE_nfft"))
            .current_dir(repo())
            .arg("run")
            .arg("--connect")
            .arg(connect)
            .arg("--vehicle")
            .arg(repo().join(vehicle))
            .arg("--estimator")
            .arg(estimator)
            .arg("--tlog")
            .arg(&tlog)
            .arg("--estimates-csv")
            .arg(&estimates)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("cannot start nfft run");
        let output = Arc::new(Mutex::new(String::new()));
        let mut err = child.stderr.take().unwrap();
        let mut out = child.stdout.take().unwrap();
        let sink = output.clone();
        let log_path = sitl.dir.join(format!("{name}.stderr"));
        let reader = std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            let mut file = std::fs::File::create(log_path).ok();
            loop {
                match err.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => {
                        if let Some(f) = file.as_mut() {
                            use std::io::Write;
                            let _ = f.write_all(&buf[..n]);
                        }
                        sink.lock()
                            .unwrap()
                            .push_str(&String::from_utf8_lossy(&buf[..n]));
                    }
                }
            }
            let mut rest = String::new();
            let _ = out.read_to_string(&mut rest);
            sink.lock().unwrap().push_str(&rest);
        });
        Bridge {
            child: Some(child),
            output,
            reader: Some(reader),
            tlog,
            estimates,
        }
    }

    /// Everything it printed, progress lines (`\r`) split into lines of their own.
    pub fn output(&self) -> String {
        self.output.lock().unwrap().replace('\r', "\n")
    }

    /// `nfft run: {t} s motor {m} Identified|Cleared (η̂ ..)`. Split on the prefix, not on
    /// lines: the event is printed right after an unterminated `\r` progress line.
    pub fn events(&self) -> Vec<BridgeEvent> {
        self.output()
            .split("nfft run:")
            .filter_map(|l| {
                let rest = l.trim_start();
                let (t, rest) = rest.split_once(" s motor ")?;
                let mut it = rest.split_whitespace();
                let motor = it.next()?.parse().ok()?;
                let identified = match it.next()? {
                    "Identified" => true,
                    "Cleared" => false,
                    _ => return None,
                };
                Some(BridgeEvent {
                    t_ms: (t.trim().parse::<f64>().ok()? * 1000.0).round() as u64,
                    motor,
                    identified,
                })
            })
            .collect()
    }

    pub fn running(&mut self) -> bool {
        self.child
            .as_mut()
            .is_some_and(|c| c.try_wait().ok().flatten().is_none())
    }

    /// SIGTERM, as a service manager stops it, and waits up to 10 s for the exit (its logs
    /// flushed); SIGKILL after that.
    pub fn stop(&mut self) {
        if let Some(c) = self.child.as_mut() {
            // SAFETY: a signal to the child we spawned and have not yet reaped.
            unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
            let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
            while std::time::Instant::now() < deadline {
                if c.try_wait().ok().flatten().is_some() {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
        }
        self.kill();
    }

    /// `nfft replay --json` of the link log this bridge wrote, stopped first so the log is
    /// whole: the same vehicle file and estimator configuration, rpm ignored as it flew.
    pub fn replay(&mut self, vehicle: &str, estimator: &Path) -> serde_json::Value {
        self.stop();
        let out = nfft_command(&[
            "replay",
            "--json",
            "--no-rpm",
            "--tlog",
            &self.tlog.display().to_string(),
            "--vehicle",
            vehicle,
            "--estimator",
            &estimator.display().to_string(),
        ]);
        assert!(
            out.status.success(),
            "nfft replay {}: {}",
            self.tlog.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).expect("nfft replay --json printed no JSON")
    }

    /// SIGKILL: no shutdown path runs, the vehicle is on its own.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        self.kill();
    }
}

/// A one-shot `nfft` subcommand (e.g. `inject`) against the vehicle; waits for it to end.
pub fn nfft_command(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_nfft"))
        .current_dir(repo())
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("cannot run nfft")
}
