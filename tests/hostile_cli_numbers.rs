//! Every numeric argument of every subcommand refuses NaN, infinities, absurd magnitudes and
//! (unless it is a signed quantity) negative values: a clean non-zero exit whose message names
//! the argument, never a panic and never a run on a value nobody meant. The arguments come from
//! clap's own list, so an argument added later is covered without touching this file.

use std::any::TypeId;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use clap::CommandFactory;

/// Arguments whose range includes negative numbers (wind components). Every other numeric
/// argument must refuse -1; a new signed argument fails here until it is listed.
const SIGNED: &[&str] = &["wind"];

/// Long enough for any parse error; a run that is still going after this accepted the value.
const PATIENCE: Duration = Duration::from_secs(4);

fn numeric(arg: &clap::Arg) -> bool {
    let t = arg.get_value_parser().type_id();
    [
        TypeId::of::<f64>(),
        TypeId::of::<f32>(),
        TypeId::of::<u8>(),
        TypeId::of::<u16>(),
        TypeId::of::<u32>(),
        TypeId::of::<u64>(),
        TypeId::of::<usize>(),
        TypeId::of::<i32>(),
        TypeId::of::<i64>(),
    ]
    .iter()
    .any(|id| t == *id)
}

struct Outcome {
    finished: bool,
    code: Option<i32>,
    stderr: String,
}

/// Runs `nfft ARGS` in a scratch folder (a value wrongly accepted must not litter the crate),
/// killed after PATIENCE.
fn run(args: &[String], scratch: &PathBuf) -> Outcome {
    let mut child = Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args(args)
        .current_dir(scratch)
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting nfft");
    let t0 = Instant::now();
    let finished = loop {
        if child.try_wait().expect("waiting for nfft").is_some() {
            break true;
        }
        if t0.elapsed() > PATIENCE {
            let _ = child.kill();
            break false;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = child.wait_with_output().expect("collecting nfft's output");
    Outcome {
        finished,
        code: out.status.code(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// The argument lists to try: for each subcommand and numeric argument, every hostile value.
fn cases() -> Vec<(String, Vec<String>)> {
    let cli = nfft::cli::Cli::command();
    let mut cases = Vec::new();
    for sub in cli.get_subcommands() {
        for arg in sub.get_arguments() {
            let Some(long) = arg.get_long() else { continue };
            if !arg.get_action().takes_values() || !numeric(arg) {
                continue;
            }
            let mut values = vec!["nan", "NaN", "inf", "-inf", "1e300", "-1e300"];
            if !SIGNED.contains(&long) {
                values.push("-1");
            }
            let width = arg.get_num_args().map_or(1, |n| n.min_values().max(1));
            for v in values {
                // Both spellings: `--x=-1`, and `--x -1`, where a leading minus must still be
                // read as the argument's value (named in the error), not as an unknown flag.
                for joined in [true, false] {
                    let mut argv = vec![sub.get_name().to_string()];
                    if width == 1 && joined {
                        argv.push(format!("--{long}={v}"));
                    } else {
                        argv.push(format!("--{long}"));
                        argv.push(v.to_string());
                        argv.extend(std::iter::repeat_n("0".to_string(), width - 1));
                    }
                    cases.push((format!("--{long}"), argv));
                }
            }
        }
    }
    cases
}

#[test]
fn every_numeric_argument_refuses_hostile_values_by_name() {
    let scratch = std::env::temp_dir().join(format!("nfft-hostile-cli-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();
    let cases = cases();
    // Guards the walk itself: an empty list would pass vacuously.
    assert!(cases.len() > 100, "only {} cases found", cases.len());
    let failures = std::sync::Mutex::new(Vec::new());
    let next = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..3 {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some((name, argv)) = cases.get(i) else {
                    break;
                };
                let o = run(argv, &scratch);
                let refused = o.finished
                    && o.code.is_some_and(|c| c != 0)
                    && !o.stderr.contains("panicked")
                    && o.stderr.contains(name.as_str());
                if !refused {
                    let first = o
                        .stderr
                        .lines()
                        .find(|l| !l.trim().is_empty())
                        .unwrap_or("");
                    failures.lock().unwrap().push(format!(
                        "nfft {}: {} (exit {:?}) {first}",
                        argv.join(" "),
                        if o.finished {
                            "finished"
                        } else {
                            "still running"
                        },
                        o.code
                    ));
                }
            });
        }
    });
    let _ = std::fs::remove_dir_all(&scratch);
    let failures = failures.into_inner().unwrap();
    assert!(
        failures.is_empty(),
        "{} of {} hostile values not refused by name:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

/// The values of the issue that are well-formed numbers but wrong for that argument: zero where
/// it means "never", a system id of 0, a motor past any frame.
#[test]
fn the_reported_values_are_refused_with_a_reason() {
    let scratch = std::env::temp_dir().join(format!("nfft-hostile-zero-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["demo", "--speedup=0"], "--speedup"),
        (&["demo", "--speedup=-2"], "--speedup"),
        (&["demo", "--speedup=nan"], "--speedup"),
        (&["sim", "--speedup=0"], "--speedup"),
        (&["sim", "--speedup=inf"], "--speedup"),
        (&["sim", "--duration=nan"], "--duration"),
        (&["sim", "--duration=0"], "--duration"),
        (&["sim", "--gusts=-1"], "--gusts"),
        (&["sim", "--wind", "nan", "0"], "--wind"),
        (&["sim", "--sysid=0"], "--sysid"),
        (&["run", "--estimates-hz=-1"], "--estimates-hz"),
        (&["run", "--heartbeat-timeout-s=0"], "--heartbeat-timeout-s"),
        (&["run", "--target-system=0"], "--target-system"),
        (&["inject", "--motor=0"], "--motor"),
        (&["evaluate", "--jobs=0"], "--jobs"),
        (&["record", "--winds=1,nan"], "--winds"),
    ];
    let mut failures = Vec::new();
    for (argv, name) in cases {
        let argv: Vec<String> = argv.iter().map(|s| s.to_string()).collect();
        let o = run(&argv, &scratch);
        if !(o.finished
            && o.code.is_some_and(|c| c != 0)
            && !o.stderr.contains("panicked")
            && o.stderr.contains(name))
        {
            failures.push(format!(
                "nfft {}: {:?} {}",
                argv.join(" "),
                o.code,
                o.stderr.trim()
            ));
        }
    }
    // The motor number is checked against ArduPilot's range, not the byte it is parsed into.
    let argv: Vec<String> = ["inject", "--motor=256"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let o = run(&argv, &scratch);
    if o.stderr.contains("0..=255") || !o.stderr.contains("1 to 12") {
        failures.push(format!("nfft inject --motor=256: {}", o.stderr.trim()));
    }
    let _ = std::fs::remove_dir_all(&scratch);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
