//! φ from a DAIML weights file (safetensors): inference against a plain matrix computation,
//! validation at load with clear errors, and a full estimator run on a trained-format model.

#![allow(clippy::needless_range_loop)]

mod estimate_support;

use std::path::PathBuf;

use estimate_support::{vehicle, Flight, Rng, Scenario, M};
use nalgebra::{DMatrix, DVector, UnitQuaternion};
use nfft::estimate::basis::{Basis, BasisInput, ForceFrame, MlpBasis};
use nfft::estimate::safetensors::{Safetensors, Tensor};
use nfft::estimate::{Estimator, EstimatorConfig, Sample, Status};
use nfft::model::MAX_MOTORS;

const LAYERS: [usize; 5] = [15, 50, 60, 50, 2]; // v_ned (3) + q (4) + 8 PWM / 1000 → h − 1 = 2

fn model(seed: u64) -> Safetensors {
    let mut rng = Rng::new(seed);
    let mut st = Safetensors::default();
    for k in 0..LAYERS.len() - 1 {
        let (i, o) = (LAYERS[k], LAYERS[k + 1]);
        let scale = (2.0 / i as f64).sqrt();
        st.tensors.insert(
            format!("phi.{k}.weight"),
            Tensor {
                shape: vec![o, i],
                data: (0..o * i).map(|_| scale * rng.normal()).collect(),
            },
        );
        st.tensors.insert(
            format!("phi.{k}.bias"),
            Tensor {
                shape: vec![o],
                data: (0..o).map(|_| 0.1 * rng.normal()).collect(),
            },
        );
    }
    for (k, v) in [
        ("format", "nfft-phi-v1"),
        ("input_layout", "v_ned,q_wxyz,pwm_div_1000"),
        ("h", "3"),
        ("motor_count", "8"),
        ("output_frame", "ned"),
        ("activation", "relu"),
    ] {
        st.metadata.insert(k.into(), v.into());
    }
    st
}

fn temp_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nfft-est-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn input(rng: &mut Rng) -> BasisInput {
    let mut pwm = [0.0; MAX_MOTORS];
    for p in pwm.iter_mut().take(M) {
        *p = 1300.0 + 300.0 * rng.uniform();
    }
    BasisInput {
        velocity_ned_mps: rng.vec3(4.0),
        body_to_ned: UnitQuaternion::from_scaled_axis(rng.vec3(0.3)),
        motor_count: M,
        thrust_fraction: [0.4; MAX_MOTORS],
        pwm_us: pwm,
    }
}

#[test]
fn inference_matches_a_plain_matrix_forward_pass() {
    let st = model(1);
    let mut mlp = MlpBasis::from_safetensors(&st, M).unwrap();
    assert_eq!(mlp.h(), 3);
    assert_eq!(mlp.frame(), ForceFrame::Ned);
    let mut rng = Rng::new(2);
    for _ in 0..20 {
        let x = input(&mut rng);
        let q = x.body_to_ned.quaternion();
        let mut v: Vec<f64> = x.velocity_ned_mps.iter().cloned().collect();
        v.extend([q.w, q.i, q.j, q.k]);
        v.extend(x.pwm_us[..M].iter().map(|p| p / 1000.0));
        let mut a = DVector::from_vec(v);
        for k in 0..LAYERS.len() - 1 {
            let w = &st.tensors[&format!("phi.{k}.weight")];
            let b = &st.tensors[&format!("phi.{k}.bias")];
            let w = DMatrix::from_row_slice(w.shape[0], w.shape[1], &w.data);
            a = w * a + DVector::from_column_slice(&b.data);
            if k < LAYERS.len() - 2 {
                a = a.map(|z| z.max(0.0));
            }
        }
        let mut out = [0.0; 3];
        mlp.eval(&x, &mut out);
        assert!(
            (out[0] - a[0]).abs() < 1e-12 && (out[1] - a[1]).abs() < 1e-12,
            "{out:?} vs {a:?}"
        );
        assert_eq!(out[2], 1.0, "the constant basis function");
    }
}

#[test]
fn bad_weights_files_are_refused_with_the_reason() {
    let path = temp_path("bad.safetensors");
    type Breakage = Box<dyn Fn(&mut Safetensors)>;
    let cases: Vec<(Breakage, &str)> = vec![
        (
            Box::new(|s| {
                s.metadata.insert("motor_count".into(), "4".into());
            }),
            "trained for 4",
        ),
        (
            Box::new(|s| {
                s.metadata.insert("h".into(), "5".into());
            }),
            "needs 4",
        ),
        (
            Box::new(|s| {
                s.metadata
                    .insert("input_layout".into(), "v_ned,attitude".into());
            }),
            "unknown group `attitude`",
        ),
        (
            Box::new(|s| {
                s.metadata.remove("format");
            }),
            "`format` missing",
        ),
        (
            Box::new(|s| {
                s.tensors.get_mut("phi.1.weight").unwrap().data[7] = f64::NAN;
            }),
            "NaN",
        ),
        (
            Box::new(|s| {
                s.tensors.get_mut("phi.0.weight").unwrap().shape = vec![50, 12];
            }),
            "phi.0.weight",
        ),
        (
            Box::new(|s| {
                s.tensors.remove("phi.2.bias");
            }),
            "phi.2.bias",
        ),
    ];
    for (break_it, expect) in cases {
        let mut st = model(3);
        break_it(&mut st);
        std::fs::write(&path, st.to_bytes()).unwrap();
        let err = MlpBasis::load(&path, M)
            .err()
            .expect("accepted a bad file")
            .to_string();
        assert!(
            err.contains(&path.display().to_string()) && err.contains(expect),
            "{err}"
        );
    }
    std::fs::write(&path, &model(3).to_bytes()[..100]).unwrap();
    let err = MlpBasis::load(&path, M).err().unwrap().to_string();
    assert!(err.contains("header"), "{err}");
}

#[test]
fn estimator_runs_on_a_trained_format_model_from_its_config() {
    let weights = temp_path("phi.safetensors");
    std::fs::write(&weights, model(4).to_bytes()).unwrap();
    let cfg_path = temp_path("estimator.toml");
    std::fs::write(
        &cfg_path,
        "[neural_fly]\nweights_file = \"phi.safetensors\"\n",
    )
    .unwrap();
    let cfg = EstimatorConfig::load(&cfg_path).unwrap();
    let mut est = Estimator::new(vehicle(), cfg).unwrap();
    let mut sc = Scenario::forward(5).with_failure(5.0, 4, 0.0);
    sc.duration_s = 6.5;
    let mut last = None;
    for e in Flight::new(sc) {
        let r = est.update(&e.sample);
        if matches!(e.sample, Sample::Imu(_)) && e.t_s > 0.1 {
            assert_eq!(r.status, Status::Updated);
            assert!(r.residual_force_ned_n.iter().all(|v| v.is_finite()));
            last = Some(r);
        }
    }
    let r = last.unwrap();
    println!(
        "with a random-weight φ: η̂ {:.2?}, φâ (NED) {:.2?}",
        &r.eta_raw[..M],
        r.residual_force_ned_n.as_slice()
    );
    assert_eq!(r.failed_mask(), 1 << 4, "η̂ {:?}", &r.eta[..M]);
}
