//! The vehicle files in params/ load, give the B0 of CONVENTIONS.md, and bad files are named.

use std::path::Path;

use nfft::model::{ModelError, Vehicle};

fn params(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("params")
        .join(name)
}

#[test]
fn every_shipped_vehicle_loads_with_lift_to_spare() {
    for (file, motors) in [
        ("octocopter.toml", 8),
        ("sitl-octa.toml", 8),
        ("quad-x.toml", 4),
        ("hexa-x.toml", 6),
    ] {
        let v = Vehicle::load(params(file)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(v.motor_count(), motors, "{file}");
        let h = v.hover_thrust_fraction();
        assert!(h > 0.25 && h < 0.5, "{file}: hover fraction {h}");
        // Hover at h on every motor must produce the weight and no moment.
        let b0 = v.b0();
        let u = nalgebra::DVector::from_element(motors, h);
        let w = &b0 * u;
        assert!((w[0] - v.mass_kg() * 9.80665).abs() < 1e-9, "{file}: {w}");
        for k in 1..4 {
            assert!(w[k].abs() < 1e-9, "{file}: moment {k} = {}", w[k]);
        }
    }
}

#[test]
fn octocopter_layout_is_the_documented_assumption() {
    let v = Vehicle::load(params("octocopter.toml")).unwrap();
    assert_eq!(v.mass_kg(), 9.4);
    let p = |m: usize| v.rotors()[m - 1].position_m;
    // Motors 4 (135°) and 5 (−45°) are diametrically opposite outboard: 1.57 m apart.
    let max = (0..8)
        .flat_map(|i| (0..8).map(move |j| (i, j)))
        .map(|(i, j)| (p(i + 1) - p(j + 1)).norm())
        .fold(0.0, f64::max);
    assert!((max - 1.57).abs() < 1e-9, "max motor distance {max}");
    // Motor 6 is rear-left: x < 0, y < 0 (FRD).
    assert!(p(6).x < 0.0 && p(6).y < 0.0);
    let b0 = v.b0();
    // B0 column 6 = T·[1, −y, x, yaw_dir·k_q] with yaw_dir +1 (CCW).
    let t = 30.0;
    assert!((b0[(0, 5)] - t).abs() < 1e-12);
    assert!((b0[(1, 5)] - (-p(6).y * t)).abs() < 1e-12);
    assert!((b0[(2, 5)] - p(6).x * t).abs() < 1e-12);
    assert!((b0[(3, 5)] - 0.016 * t).abs() < 1e-12);
    // Motor 1 is CW: negative yaw moment.
    assert!(b0[(3, 0)] < 0.0);
}

#[test]
fn sitl_octa_factors_are_arducopter_plus_octa_factors() {
    let v = Vehicle::load(params("sitl-octa.toml")).unwrap();
    let t = v.nominal_factors();
    // AP_MotorsMatrix::add_motor(angle): roll = cos(angle+90°), pitch = cos(angle), then
    // normalise_rpy_factors to ±0.5; yaw ±1 → ±0.5; throttle 1.
    let angles = [0.0f32, 180.0, 45.0, 135.0, -45.0, -135.0, -90.0, 90.0];
    let yaw = [-1.0f32, -1.0, 1.0, 1.0, 1.0, 1.0, -1.0, -1.0];
    for (i, r) in t.rows().iter().enumerate() {
        let a = angles[i].to_radians();
        assert!(
            (r.roll - 0.5 * (a + std::f32::consts::FRAC_PI_2).cos()).abs() < 1e-6,
            "motor {} roll {}",
            i + 1,
            r.roll
        );
        assert!(
            (r.pitch - 0.5 * a.cos()).abs() < 1e-6,
            "motor {} pitch {}",
            i + 1,
            r.pitch
        );
        assert!((r.yaw - 0.5 * yaw[i]).abs() < 1e-6);
        assert!((r.throttle - 1.0).abs() < 1e-6);
    }
    // SITL's hover PWM: thrust 0.39 → 1590.7 µs (the .tlogs show 1590.7).
    let pwm = v
        .output_chain()
        .thrust_fraction_to_pwm(v.hover_thrust_fraction());
    assert!((pwm - 1590.7).abs() < 0.1, "{pwm}");
}

fn load_str(text: &str) -> ModelError {
    Vehicle::from_toml_str(text, Path::new("params/bad.toml")).unwrap_err()
}

const GOOD: &str = include_str!("../params/quad-x.toml");

#[test]
fn bad_files_name_the_file_line_and_field() {
    // A wrong type.
    let bad = GOOD.replace("mass_kg = 1.5", "mass_kg = \"heavy\"");
    let e = load_str(&bad);
    let line = bad.lines().position(|l| l.starts_with("mass_kg")).unwrap() + 1;
    match &e {
        ModelError::Field {
            path,
            line: l,
            field,
            ..
        } => {
            assert_eq!(path, Path::new("params/bad.toml"));
            assert_eq!(*l, line, "{e}");
            assert_eq!(field, "mass_kg", "{e}");
        }
        other => panic!("expected a field error, got {other}"),
    }
    assert!(
        e.to_string()
            .starts_with(&format!("params/bad.toml:{line}: field `mass_kg`")),
        "{e}"
    );

    // A value out of range inside an array of tables.
    let bad = GOOD.replacen("max_thrust_n = 9.0", "max_thrust_n = -9.0", 1);
    let e = load_str(&bad);
    let line = bad
        .lines()
        .position(|l| l.contains("max_thrust_n = -9.0"))
        .unwrap()
        + 1;
    assert!(
        matches!(&e, ModelError::Field { line: l, field, .. } if *l == line && field == "max_thrust_n"),
        "{e}"
    );

    // An output-chain field out of range.
    let bad = GOOD.replace("thrust_hover = 0.409", "thrust_hover = 1.7");
    let e = load_str(&bad);
    let line = bad
        .lines()
        .position(|l| l.contains("thrust_hover = 1.7"))
        .unwrap()
        + 1;
    assert!(
        matches!(&e, ModelError::Field { line: l, field, .. } if *l == line && field == "thrust_hover"),
        "{e}"
    );

    // NaN.
    let bad = GOOD.replace("mass_kg = 1.5", "mass_kg = nan");
    assert!(matches!(load_str(&bad), ModelError::Field { field, .. } if field == "mass_kg"));

    // Unknown and missing fields.
    let bad = GOOD.replace("mass_kg = 1.5", "mass_kg = 1.5\nmas_kg = 2");
    let e = load_str(&bad);
    assert!(
        matches!(&e, ModelError::Field { field, .. } if field == "mas_kg"),
        "{e}"
    );
    let bad = GOOD.replace("mass_kg = 1.5", "");
    let e = load_str(&bad);
    assert!(
        matches!(&e, ModelError::Field { field, .. } if field == "mass_kg"),
        "{e}"
    );

    // A TOML syntax error points at its line and the key written there.
    let bad = GOOD.replace("mass_kg = 1.5", "mass_kg = 1.5.3");
    let e = load_str(&bad);
    let line = bad.lines().position(|l| l.starts_with("mass_kg")).unwrap() + 1;
    assert!(
        matches!(&e, ModelError::Field { line: l, field, .. } if *l == line && field == "mass_kg"),
        "{e}"
    );

    // Motors not numbered 1..m.
    let bad = GOOD.replacen("motor = 2", "motor = 1", 1);
    assert!(matches!(load_str(&bad), ModelError::Vehicle { .. }));

    // Not enough lift.
    let bad = GOOD.replace("max_thrust_n = 9.0", "max_thrust_n = 2.0");
    assert!(matches!(load_str(&bad), ModelError::Vehicle { .. }));

    // A missing file.
    let e = Vehicle::load("params/does-not-exist.toml").unwrap_err();
    assert!(matches!(e, ModelError::Io { .. }) && e.to_string().contains("does-not-exist.toml"));
}
