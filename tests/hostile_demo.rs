//! `nfft demo` fails, saying why, when its flight proves nothing: a simulator that fell behind
//! the speed-up, a bridge that never took part, a vehicle that is none of the mixer script's layouts. Its summary
//! reads as words.

use std::process::Command;

fn demo(args: &[&str]) -> (bool, String, String) {
    let out_dir = std::env::temp_dir().join(format!(
        "nfft-hostile-demo-{}-{}",
        std::process::id(),
        args.join("_").replace(['/', '.'], "")
    ));
    let out = Command::new(env!("CARGO_BIN_EXE_nfft"))
        .arg("demo")
        .args(args)
        .arg("--out")
        .arg(&out_dir)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&out_dir);
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_speedup_beyond_the_machine_fails_with_the_reason() {
    let (ok, _, err) = demo(&["--speedup", "1000", "--no-baseline"]);
    assert!(!ok, "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        err.contains("could not keep up with --speedup 1000")
            || err.contains("the bridge never ran")
            || err.contains("after the motor failed"),
        "{err}"
    );
}

#[test]
fn a_vehicle_the_scenario_cannot_fly_is_refused_before_flying() {
    // The quad-X with one rotor's spin reversed: a valid vehicle file, but none of the mixer
    // script's layouts, so the simulator has no nominal mixer to fly it with.
    let quad = std::fs::read_to_string("params/quad-x.toml").unwrap();
    let spin = quad.find("spin = \"ccw\"").unwrap();
    let odd = format!("{}spin = \"cw\"{}", &quad[..spin], &quad[spin + 12..]);
    let path = std::env::temp_dir().join(format!("nfft-odd-quad-{}.toml", std::process::id()));
    std::fs::write(&path, odd).unwrap();
    let path = path.display().to_string();
    let t0 = std::time::Instant::now();
    let (ok, _, err) = demo(&["--vehicle", &path, "--no-baseline"]);
    let _ = std::fs::remove_file(&path);
    assert!(!ok, "{err}");
    assert!(
        err.contains(&path)
            && err.contains("(4 motors)")
            && err.contains("none of the mixer script's layouts"),
        "{err}"
    );
    assert!(t0.elapsed().as_secs() < 5, "refused only after flying");
}

#[test]
fn the_summary_reads_as_words() {
    let (ok, out, err) = demo(&["--speedup", "8", "--no-baseline"]);
    assert!(ok, "{out}{err}");
    assert!(!out.contains("Some(") && !out.contains("None"), "{out}");
    assert!(out.contains("motor 6 identified, isolated "), "{out}");
    assert!(
        out.contains("s after onset; new mixer acked by Lua "),
        "{out}"
    );
}
