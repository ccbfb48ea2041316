//! The estimate log of `nfft run --estimates-csv` (and of `nfft demo`, `nfft replay --out`):
//! its columns, its decimation, and that a logger that falls behind costs the estimator
//! nothing but dropped, counted rows.

use std::time::{Duration, Instant};

use nfft::model::MAX_MOTORS;
use nfft::run::estimate_log::{
    csv_header, motor_count_of_header, AllocationEvent, EstimateLogConfig, EstimateLogRow,
    EstimateLogger,
};

fn row(t_ms: u64) -> EstimateLogRow {
    let mut eta = [1.0; MAX_MOTORS];
    eta[5] = 0.07;
    EstimateLogRow {
        time_us: t_ms * 1000,
        motor_count: 8,
        flying: true,
        eta_raw: eta,
        eta,
        residual_force_ned_n: [1.5, -2.0, 0.25],
        table: None,
        allocation: AllocationEvent::None,
        estimator_us: 12.0,
        allocation_us: f64::NAN,
        dropped: 0,
        ambiguous: false,
        separation: f64::INFINITY,
        allocation_timeouts: 0,
    }
}

fn temp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("nfft-estlog-{}-{name}", std::process::id()))
}

#[test]
fn a_full_channel_drops_and_counts_rows_without_waiting() {
    let path = temp("full.csv");
    let (handle, logger) = EstimateLogger::new(EstimateLogConfig {
        capacity: 4,
        rate_hz: 0.0,
        ..EstimateLogConfig::csv(&path, 8)
    })
    .unwrap();
    // Nobody reads yet: four rows fit, the next two are dropped at once (a blocking send would
    // hang this test here).
    for k in 0..6 {
        handle.log(row(k));
    }
    assert_eq!(handle.dropped(), 2);
    assert_eq!(handle.pending(), 4);
    let logger = std::thread::spawn(move || logger.run_blocking());
    let deadline = Instant::now() + Duration::from_secs(10);
    while handle.pending() > 0 {
        assert!(Instant::now() < deadline, "the logger did not drain");
        std::thread::sleep(Duration::from_millis(5));
    }
    handle.log(row(6));
    drop(handle);
    let summary = logger.join().unwrap().unwrap();
    assert_eq!(
        (summary.received, summary.written, summary.dropped),
        (5, 5, 2)
    );

    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], csv_header(8));
    assert_eq!(lines.len(), 6);
    let cols: Vec<&str> = lines[0].split(',').collect();
    let col = |line: &str, name: &str| {
        let k = cols.iter().position(|c| *c == name).unwrap();
        line.split(',').nth(k).unwrap().to_string()
    };
    // The row logged after the drops carries their count; the earlier ones none.
    assert_eq!(col(lines[4], "dropped"), "0");
    assert_eq!(col(lines[5], "dropped"), "2");
    assert_eq!(col(lines[5], "time_us"), "6000");
    assert_eq!(col(lines[5], "eta_6"), "0.0700");
    assert_eq!(col(lines[5], "force_e_n"), "-2.000");
    assert_eq!(col(lines[5], "estimator_us"), "12.0");
    // No allocation ran and no mixer is known: those cells are empty, not zero.
    assert_eq!(col(lines[5], "allocation_us"), "");
    assert_eq!(col(lines[5], "roll_1"), "");
    // Fewer than two suspects: not ambiguous, no separation.
    assert_eq!(col(lines[5], "ambiguous"), "0");
    assert_eq!(col(lines[5], "separation"), "");
    std::fs::remove_file(path).unwrap();
}

#[test]
fn the_log_is_decimated_to_its_rate_but_keeps_every_allocation() {
    let path = temp("rate.csv");
    let (handle, logger) = EstimateLogger::new(EstimateLogConfig {
        keep_rows: true,
        rate_hz: 10.0,
        ..EstimateLogConfig::csv(&path, 8)
    })
    .unwrap();
    // 2 s of estimates at 200 Hz, with one allocation between two 10 Hz rows.
    for k in 0..400 {
        let mut r = row(k * 5);
        if k == 33 {
            r.allocation = AllocationEvent::DroppedAxis(nfft::allocate::Axis::Yaw);
            r.allocation_us = 250.0;
        }
        handle.log(r);
    }
    drop(handle);
    let summary = logger.run_blocking().unwrap();
    assert_eq!(summary.received, 400);
    assert_eq!(summary.written, 21, "20 rows at 10 Hz and the allocation");
    assert_eq!(summary.rows.len(), 21);
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(motor_count_of_header(text.lines().next().unwrap()), Some(8));
    let alloc: Vec<&str> = text
        .lines()
        .filter(|l| l.contains(",dropped_yaw,"))
        .collect();
    assert_eq!(alloc.len(), 1);
    assert!(alloc[0].starts_with("165000,"), "{}", alloc[0]);
    assert!(alloc[0].contains(",250.0,"), "{}", alloc[0]);
    std::fs::remove_file(path).unwrap();
}

#[test]
fn run_refuses_an_estimate_log_it_cannot_create_and_names_it() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args([
            "run",
            "--connect",
            "udpin:127.0.0.1:0",
            "--vehicle",
            "params/octocopter.toml",
            "--estimates-csv",
            "/nonexistent-nfft-dir/estimates.csv",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent-nfft-dir/estimates.csv"), "{err}");
}
