//! Finding and starting the real ArduCopter SITL binary, one fresh instance per test.

use std::fs::{self, File};
use std::net::TcpListener;
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// Instances 1..3 belong to another suite on the same machine; ours take the rest of 4..19.
const INSTANCES: std::ops::RangeInclusive<u16> = 4..=19;

/// Measured on the 2-core CI machine: at 1× the bridge's wall-clock pacing (20 ms uplink pace,
/// 100 ms heartbeats) maps one to one onto vehicle time, so the latencies asserted are the ones
/// a real flight would see. docs/sitl.md has the figures at other speedups.
pub const DEFAULT_SPEEDUP: f64 = 1.0;

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[derive(Clone, Debug)]
pub struct SitlBinary {
    pub bin: PathBuf,
    pub defaults_dir: PathBuf,
}

/// `NFFT_SITL` (an arducopter binary) or `../shared/sitl/bin/arducopter`. `None` means skip,
/// which CI does not allow: there a missing SITL is a failure, not a pass.
pub fn locate(test: &str) -> Option<SitlBinary> {
    let bin = match std::env::var_os("NFFT_SITL") {
        Some(p) => PathBuf::from(p),
        None => repo().join("../shared/sitl/bin/arducopter"),
    };
    if !bin.is_file() {
        let why = format!(
            "ArduCopter SITL not found at {} (set NFFT_SITL to an arducopter binary)",
            bin.display()
        );
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("{test}: {why}; CI=true, so this is a failure");
        }
        eprintln!("SKIP {test}: {why}");
        return None;
    }
    let defaults_dir = bin
        .parent()
        .and_then(Path::parent)
        .map(|p| p.join("default_params"))
        .unwrap_or_default();
    assert!(
        defaults_dir.join("copter.parm").is_file(),
        "{test}: {} has no copter.parm beside the SITL binary",
        defaults_dir.display()
    );
    Some(SitlBinary { bin, defaults_dir })
}

pub fn speedup() -> f64 {
    match std::env::var("NFFT_SITL_SPEEDUP") {
        Ok(s) => {
            let v: f64 = s
                .parse()
                .unwrap_or_else(|_| panic!("NFFT_SITL_SPEEDUP={s}: not a number"));
            assert!(
                v > 0.0 && v <= 20.0,
                "NFFT_SITL_SPEEDUP={v}: expected 0..20"
            );
            v
        }
        Err(_) => DEFAULT_SPEEDUP,
    }
}

/// An exclusive claim on one SITL instance number, held by flock so that a crashed test
/// releases it and parallel `cargo test` runs on one machine do not share ports.
struct InstanceLock {
    _file: File,
    instance: u16,
}

fn claim_instance() -> InstanceLock {
    for i in INSTANCES {
        let path = std::env::temp_dir().join(format!("nfft-sitl-instance-{i}.lock"));
        let Ok(file) = File::create(&path) else {
            continue;
        };
        // SAFETY: flock on a descriptor we own; released when the file is closed.
        let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if r != 0 {
            continue;
        }
        // Someone outside our locking (a hand-started SITL) may hold the ports.
        let base = 5760 + 10 * i;
        let free = [base, base + 2, base + 3]
            .iter()
            .all(|&p| TcpListener::bind(("127.0.0.1", p)).is_ok());
        if free {
            return InstanceLock {
                _file: file,
                instance: i,
            };
        }
    }
    panic!("no free SITL instance in {INSTANCES:?}: every lock or port is taken");
}

pub struct Sitl {
    child: Option<Child>,
    lock: InstanceLock,
    pub dir: PathBuf,
    pub speedup: f64,
    args: Vec<String>,
    bin: PathBuf,
}

/// A SITL airframe as the tests fly it: SITL's model, its defaults, the shipped .parm and
/// vehicle file, and the mixer script's layout (NFFT_FRAME) for it.
pub struct Frame {
    pub model: &'static str,
    /// Defaults beside the binary, after copter.parm.
    pub defaults: &'static [&'static str],
    pub parm: &'static str,
    pub vehicle: &'static str,
    pub nfft_frame: u8,
}

pub const OCTA: Frame = Frame {
    model: "octa",
    defaults: &["copter-octa.parm"],
    parm: "params/sitl-octa.parm",
    vehicle: "params/sitl-octa.toml",
    nfft_frame: 0,
};

/// SITL's `hexax` is the hexa-X of ArduPilot's HEXA/X motor order (`hexa` is the plus hexa).
pub const HEXA_X: Frame = Frame {
    model: "hexax",
    defaults: &["copter-hexa.parm"],
    parm: "params/sitl-hexa.parm",
    vehicle: "params/sitl-hexa.toml",
    nfft_frame: 3,
};

/// SITL's `x` is the quad-X of ArduPilot's QUAD/X motor order (`quad` is the plus quad).
pub const QUAD_X: Frame = Frame {
    model: "x",
    defaults: &[],
    parm: "params/sitl-quad.parm",
    vehicle: "params/sitl-quad.toml",
    nfft_frame: 2,
};

impl Sitl {
    /// A fresh vehicle (-w) in its own directory, with lua/ copied in and the shipped .parm on
    /// top of SITL's own octa defaults, exactly as README's SITL section has a user do it.
    pub fn start(bin: &SitlBinary, label: &str) -> Sitl {
        Sitl::start_frame(bin, label, &OCTA)
    }

    /// As [`Sitl::start`], for `frame`.
    pub fn start_frame(bin: &SitlBinary, label: &str, frame: &Frame) -> Sitl {
        let lock = claim_instance();
        let i = lock.instance;
        let dir = std::env::temp_dir().join(format!("nfft-sitl-{label}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(dir.join("scripts")).unwrap();
        for entry in fs::read_dir(repo().join("lua")).unwrap() {
            let p = entry.unwrap().path();
            if p.extension().is_some_and(|e| e == "lua") {
                fs::copy(&p, dir.join("scripts").join(p.file_name().unwrap())).unwrap();
            }
        }
        let mut defaults = vec![bin.defaults_dir.join("copter.parm")];
        defaults.extend(frame.defaults.iter().map(|d| bin.defaults_dir.join(d)));
        defaults.push(repo().join(frame.parm));
        let defaults = defaults
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(",");
        let speedup = speedup();
        let mut sitl = Sitl {
            child: None,
            lock,
            dir,
            speedup,
            args: vec![
                "--model".into(),
                frame.model.into(),
                "--serial0".into(),
                "tcp:0".into(),
                format!("-I{i}"),
                "--speedup".into(),
                speedup.to_string(),
                "--defaults".into(),
                defaults,
            ],
            bin: bin.bin.clone(),
        };
        sitl.spawn(true);
        eprintln!(
            "[{label}] SITL {} instance {i} at {}x in {}",
            frame.model,
            speedup,
            sitl.dir.display()
        );
        sitl
    }

    fn spawn(&mut self, wipe: bool) {
        let out = fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.dir.join("sitl.log"))
            .unwrap();
        let child = Command::new(&self.bin)
            .current_dir(&self.dir)
            .args(&self.args)
            .args(if wipe { &["-w"][..] } else { &[][..] })
            .stdin(Stdio::null())
            .stdout(out.try_clone().unwrap())
            .stderr(out)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", self.bin.display()));
        self.child = Some(child);
    }

    /// Stops the autopilot and starts it again on its own eeprom.bin (no -w): what a reboot
    /// keeps, such as a script parameter set after the script first ran, it keeps.
    pub fn restart(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        self.spawn(false);
    }

    pub fn instance(&self) -> u16 {
        self.lock.instance
    }

    pub fn gcs_port(&self) -> u16 {
        5760 + 10 * self.instance()
    }

    /// SERIAL1, where the companion's MAVLink goes.
    pub fn companion_connect(&self) -> String {
        format!("tcp:127.0.0.1:{}", 5762 + 10 * self.instance())
    }

    pub fn log_tail(&self, lines: usize) -> String {
        let text = fs::read_to_string(self.dir.join("sitl.log")).unwrap_or_default();
        let all: Vec<&str> = text.lines().collect();
        all[all.len().saturating_sub(lines)..].join("\n")
    }
}

impl Drop for Sitl {
    fn drop(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
        if std::thread::panicking() || std::env::var_os("NFFT_SITL_KEEP").is_some() {
            eprintln!("SITL files kept for inspection: {}", self.dir.display());
        } else {
            let _ = fs::remove_dir_all(&self.dir);
        }
    }
}
