//! Runs tests/py/*.py under a Python that has pymavlink (from PyPI), for the interop tests.
//!
//! The interpreter is $NFFT_PYTHON (.ci/run sets it to its venv), else this checkout's .venv,
//! else a venv that the tests make under target/ with pymavlink from PyPI.
//! Without pymavlink the tests FAIL: an interop test that passes without its peer proves
//! nothing. Set NFFT_SKIP_PYMAVLINK=1 to skip them on purpose (never under CI=true).
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

fn has_pymavlink(py: &Path) -> bool {
    Command::new(py)
        .args(["-c", "import pymavlink"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// A venv under target/ with pymavlink from PyPI, made once per test process. This keeps
/// `cargo test --release` working on a fresh machine that has only python3 besides Rust.
fn bootstrap_venv() -> Result<PathBuf, String> {
    static VENV: std::sync::OnceLock<Result<PathBuf, String>> = std::sync::OnceLock::new();
    VENV.get_or_init(|| {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/pymavlink-venv");
        let py = dir.join("bin/python");
        if has_pymavlink(&py) {
            return Ok(py);
        }
        let run = |cmd: &mut Command| -> Result<(), String> {
            let out = cmd.output().map_err(|e| format!("{cmd:?}: {e}"))?;
            if out.status.success() {
                Ok(())
            } else {
                Err(format!(
                    "{cmd:?} failed: {}",
                    String::from_utf8_lossy(&out.stderr)
                ))
            }
        };
        eprintln!("creating {} with pymavlink from PyPI (once)", dir.display());
        run(Command::new("python3").args(["-m", "venv"]).arg(&dir))?;
        run(Command::new(&py).args(["-m", "pip", "install", "--quiet", "pymavlink>=2.4.40"]))?;
        if has_pymavlink(&py) {
            Ok(py)
        } else {
            Err(format!("{} still cannot import pymavlink", py.display()))
        }
    })
    .clone()
}

pub fn python() -> Option<PathBuf> {
    let candidates: Vec<PathBuf> = std::env::var_os("NFFT_PYTHON")
        .map(PathBuf::from)
        .into_iter()
        .chain([Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python")])
        .collect();
    if let Some(py) = candidates.iter().find(|py| has_pymavlink(py)) {
        return Some(py.clone());
    }
    let ci = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1");
    let skip = std::env::var("NFFT_SKIP_PYMAVLINK").is_ok_and(|v| v == "1");
    if skip && !ci {
        eprintln!("SKIPPED: pymavlink interop (NFFT_SKIP_PYMAVLINK=1)");
        return None;
    }
    match bootstrap_venv() {
        Ok(py) => Some(py),
        Err(e) => panic!(
            "no Python with pymavlink among {candidates:?}, and making one failed: {e}. \
             Run .ci/run, or `python3 -m venv .venv && .venv/bin/pip install pymavlink`, or set NFFT_PYTHON"
        ),
    }
}

pub fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/py")
        .join(name)
}

/// A pymavlink peer process (tests/py/peer.py). Killed on drop.
pub struct Peer {
    child: Child,
    lines: mpsc::Receiver<String>,
    /// What it printed after READY: its address, or its PTY's path.
    pub info: String,
}

impl Peer {
    pub fn spawn(python: &Path, args: &[&str]) -> Peer {
        let mut child = Command::new(python)
            .arg("-u")
            .arg(script("peer.py"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start the pymavlink peer");
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let first = lines
            .recv_timeout(Duration::from_secs(20))
            .expect("the pymavlink peer did not start within 20 s");
        let info = first
            .strip_prefix("READY ")
            .unwrap_or_else(|| panic!("peer said `{first}`, expected READY"))
            .to_string();
        Peer { child, lines, info }
    }

    /// Waits (bounded) for the peer's JSON report.
    pub fn report(mut self, limit: Duration) -> serde_json::Value {
        let line = self
            .lines
            .recv_timeout(limit)
            .unwrap_or_else(|_| panic!("no report from the pymavlink peer within {limit:?}"));
        let _ = self.child.wait();
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("peer report `{line}`: {e}"))
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// pymavlink's reading of a .tlog (tests/py/read_tlog.py).
pub fn read_tlog(python: &Path, path: &Path) -> serde_json::Value {
    let out = Command::new(python)
        .arg(script("read_tlog.py"))
        .arg(path)
        .output()
        .expect("run read_tlog.py");
    assert!(
        out.status.success(),
        "read_tlog.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("read_tlog.py prints JSON")
}

pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free UDP port")
}

pub fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free TCP port")
}

pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nfft-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("create a temp dir");
    dir
}
