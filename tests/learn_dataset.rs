//! `nfft train`'s data path (no `train` feature needed): telemetry CSV written by the
//! recorder and read back, real ArduCopter SITL .tlogs, labels from the estimator's residual
//! meter, failure segments excluded by the estimator's identification, and clear errors.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use nfft::learn::dataset::{load, LoadOptions};
use nfft::learn::evaluate;
use nfft::learn::record::{record, RecordConfig};
use nfft::learn::telemetry_csv::{CsvWriter, TelemetryRow};
use nfft::model::Vehicle;
use nfft::sim::{FailureEvent, FailureKind, ImuConfig, SimConfig, SimVehicle, SimVehicleConfig};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nfft-learn-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn octo() -> Vehicle {
    Vehicle::load("params/octocopter.toml").unwrap()
}

#[test]
fn recorded_csv_loads_at_50_hz_with_labels_that_track_the_true_aerodynamic_force() {
    let vehicle = octo();
    let dir = tmp("rec");
    let cfg = RecordConfig {
        winds_mps: vec![0.0, 6.0],
        seconds_per_condition: 30.0,
        ..RecordConfig::default()
    };
    let recorded = record(&vehicle, &cfg, &dir).unwrap();
    assert_eq!(recorded.len(), 2);
    let mut label_means = Vec::new();
    for r in &recorded {
        assert_eq!(r.rows, 6000, "30 s at 200 Hz");
        let conds = load(&r.file, &vehicle, &LoadOptions::default()).unwrap();
        assert_eq!(conds.len(), 1);
        let c = &conds[0];
        // 50 Hz over 30 s, less the filters' start.
        assert!(
            (1450..=1500).contains(&c.rows.len()),
            "{} rows",
            c.rows.len()
        );
        assert_eq!(c.excluded_failure, 0, "no failure in a nominal flight");
        let mean_label =
            c.rows.iter().map(|r| r.force_ned_n().norm()).sum::<f64>() / c.rows.len() as f64;
        eprintln!(
            "{}: {} rows, mean |label| {:.2} N, mean |true aero force| {:.2} N, mean MSE {:.3}, drag·a MSE {:.3}",
            c.name,
            c.rows.len(),
            mean_label,
            r.mean_true_force_n,
            evaluate::mean_mse(&c.rows),
            evaluate::fitted_mse(&mut nfft::estimate::basis::DragBasis::default(), &c.rows)
        );
        label_means.push((mean_label, r.mean_true_force_n));
    }
    // The residual meter measures what the simulator applied (IMU noise and bias aside).
    for (label, truth) in &label_means {
        assert!(
            (label - truth).abs() < 0.25 * truth + 0.5,
            "{label} vs {truth}"
        );
    }
    assert!(label_means[1].0 > 1.5 * label_means[0].0, "{label_means:?}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A flight with motor 3 dead from 20 s to 24 s, written as telemetry CSV.
fn flight_with_failure(path: &Path) {
    let vehicle = octo();
    let cfg = SimVehicleConfig {
        sim: SimConfig {
            imu: ImuConfig::typical(),
            ground_z_ned_m: None,
            ..SimConfig::default()
        },
        ..SimVehicleConfig::default()
    };
    let mut sim = SimVehicle::new(vehicle.clone(), cfg);
    sim.inject_failure(FailureEvent {
        motor: 3,
        start_s: 20.0,
        end_s: Some(24.0),
        kind: FailureKind::PwmMultiplier { multiplier: 0.0 },
    });
    let mut out = CsvWriter::create(path, 8).unwrap();
    for k in 0..(40 * 1200) {
        sim.step();
        if k % 6 == 0 {
            out.write(&TelemetryRow::from_sim(&sim.telemetry()))
                .unwrap();
        }
    }
    out.finish().unwrap();
}

#[test]
fn failure_segment_is_excluded_by_the_identification() {
    let dir = tmp("fail");
    let path = dir.join("failure.csv");
    flight_with_failure(&path);
    let c = &load(&path, &octo(), &LoadOptions::default()).unwrap()[0];
    eprintln!(
        "{} rows kept, {} excluded",
        c.rows.len(),
        c.excluded_failure
    );
    // 4 s of failure at 50 Hz, plus the 1 s margin on each side of what was identified.
    assert!(c.excluded_failure >= 200, "{}", c.excluded_failure);
    assert!(c.excluded_failure <= 450, "{}", c.excluded_failure);
    let inside = c
        .rows
        .iter()
        .filter(|r| (20_000_000..24_000_000).contains(&r.time_us))
        .count();
    assert_eq!(inside, 0, "rows kept during the failure");
    assert!(c.rows.len() > 1400, "{}", c.rows.len());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sitl_tlogs_load_and_the_dead_motor_segment_is_excluded() {
    let vehicle = Vehicle::load("params/sitl-octa.toml").unwrap();
    let opts = LoadOptions::default();
    let nominal = &load(
        Path::new("tests/data/sitl/fwd8-nominal.tlog"),
        &vehicle,
        &opts,
    )
    .unwrap()[0];
    eprintln!(
        "fwd8-nominal: {} rows, {} excluded",
        nominal.rows.len(),
        nominal.excluded_failure
    );
    assert_eq!(nominal.name, "fwd8-nominal");
    assert!(nominal.rows.len() > 1000, "{}", nominal.rows.len());
    assert!(
        nominal.excluded_failure * 50 < nominal.rows.len(),
        "{} of {} excluded in a nominal flight",
        nominal.excluded_failure,
        nominal.rows.len()
    );
    // Forward flight at 8 m/s: a drag force against the motion the label must show.
    let v_mean: Vector3<f64> = nominal
        .rows
        .iter()
        .map(|r| r.input.velocity_ned_mps)
        .sum::<Vector3<f64>>()
        / nominal.rows.len() as f64;
    let f_mean: Vector3<f64> = nominal
        .rows
        .iter()
        .map(|r| r.force_ned_n())
        .sum::<Vector3<f64>>()
        / nominal.rows.len() as f64;
    eprintln!("mean velocity {v_mean:?}, mean residual force {f_mean:?}");
    assert!(f_mean.dot(&v_mean) < 0.0, "drag opposes the motion");

    let dead = &load(
        Path::new("tests/data/sitl/hover-m1-dead.tlog"),
        &vehicle,
        &opts,
    )
    .unwrap()[0];
    eprintln!(
        "hover-m1-dead: {} rows, {} excluded",
        dead.rows.len(),
        dead.excluded_failure
    );
    // The sidecar: motor 1 dead from 62.476 s to 72.486 s (time since boot).
    let inside = dead
        .rows
        .iter()
        .filter(|r| (62_476_000..72_486_000).contains(&r.time_us))
        .count();
    assert_eq!(inside, 0, "rows kept while motor 1 was dead");
    assert!(dead.excluded_failure >= 450, "{}", dead.excluded_failure);
}

#[test]
fn bad_csv_is_refused_naming_file_line_and_column() {
    let dir = tmp("bad");
    let vehicle = octo();
    let header = "time_us,ax_mps2,ay_mps2,az_mps2,gx_radps,gy_radps,gz_radps,qw,qx,qy,qz,pn_m,pe_m,pd_m,vn_mps,ve_mps,vd_mps,pwm1_us,pwm2_us,pwm3_us,pwm4_us,pwm5_us,pwm6_us,pwm7_us,pwm8_us";
    let row = "1000,0,0,-9.8,0,0,0,1,0,0,0,0,0,-10,0,0,0,1500,1500,1500,1500,1500,1500,1500,1500";
    let cases = [
        ("missing.csv", header.replace(",pwm8_us", ""), "pwm8_us"),
        (
            "nan.csv",
            format!("{header}\n{row}\n{}", row.replace("-9.8", "NaN")),
            ":3: column `az_mps2`",
        ),
        (
            "text.csv",
            format!("{header}\n{}", row.replace(",1,0,0,0,", ",one,0,0,0,")),
            ":2: column `qw`",
        ),
        (
            "short.csv",
            format!("{header}\n1000,0,0"),
            ":2: expected 25 fields",
        ),
        (
            "quat.csv",
            format!("{header}\n{}", row.replace(",1,0,0,0,", ",0,0,0,0,")),
            "unit quaternion",
        ),
    ];
    for (name, text, expect) in cases {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let err = load(&p, &vehicle, &LoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains(name) && err.contains(expect), "{name}: {err}");
    }
    let p = dir.join("flight.txt");
    std::fs::write(&p, "x").unwrap();
    let err = load(&p, &vehicle, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("expected a .tlog or .csv"), "{err}");
    // A flight that never leaves the ground has nothing to learn from.
    let p = dir.join("ground.csv");
    let rows: Vec<String> = (1..200)
        .map(|k| {
            row.replace("1000,", &format!("{},", k * 5000))
                .replace(",-10,", ",0,")
        })
        .collect();
    std::fs::write(&p, format!("{header}\n{}", rows.join("\n"))).unwrap();
    let err = load(&p, &vehicle, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("no usable rows"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[cfg(not(feature = "train"))]
#[test]
fn train_without_the_feature_says_how_to_get_it() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args(["train", "--data", "x.csv"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--features train"), "{err}");
}
