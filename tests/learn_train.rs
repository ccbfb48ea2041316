//! DAIML end to end on a short simulated recording (`--features train`): the loss falls, the
//! weights file loads through the estimator's own loader and is refused for the wrong
//! vehicle, and the gradient through the least-squares solve is the true one.
#![cfg(feature = "train")]

use std::path::PathBuf;

use candle_core::{Device, Tensor, Var};
use nfft::estimate::basis::{Basis, ForceFrame, MlpBasis};
use nfft::estimate::config::EstimatorConfig;
use nfft::estimate::nfft::Estimator;
use nfft::estimate::residual::VehicleParams;
use nfft::learn::daiml::{solve_a, DaimlConfig};
use nfft::learn::dataset::LoadOptions;
use nfft::learn::record::{record, RecordConfig};
use nfft::learn::train_run::{run, TrainJob};
use nfft::model::Vehicle;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nfft-train-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn short_training_lowers_the_loss_and_writes_a_file_the_estimator_loads() {
    let vehicle = Vehicle::load("params/octocopter.toml").unwrap();
    let dir = tmp("e2e");
    let cfg = RecordConfig {
        winds_mps: vec![0.0, 3.0, 6.0],
        seconds_per_condition: 40.0,
        ..RecordConfig::default()
    };
    let files: Vec<PathBuf> = record(&vehicle, &cfg, &dir)
        .unwrap()
        .into_iter()
        .map(|r| r.file)
        .collect();
    let out = dir.join("phi.safetensors");
    let job = TrainJob {
        data: files,
        validate: vec![],
        test: vec![],
        vehicle: vehicle.clone(),
        load: LoadOptions::default(),
        layout: "v_ned,q_wxyz,pwm_div_1000".into(),
        frame: ForceFrame::Ned,
        daiml: DaimlConfig {
            epochs: 150,
            eval_every: 10,
            // A larger step than the published 5e-4 so that a few epochs show the trend.
            lr_phi: 2e-3,
            ..DaimlConfig::default()
        },
        out: out.clone(),
        progress: false,
    };
    let report = run(&job).unwrap();
    let first: f64 = report.log[..10].iter().map(|e| e.train_mse).sum::<f64>() / 10.0;
    let last: f64 = report.log[report.log.len() - 10..]
        .iter()
        .map(|e| e.train_mse)
        .sum::<f64>()
        / 10.0;
    eprintln!(
        "{} rows, {} epochs in {:.1} s: train MSE {first:.3} → {last:.3} N², best epoch {} val {:.3}",
        report.train_rows, report.epochs_run, report.train_seconds, report.best_epoch, report.best_val_mse
    );
    for s in &report.scores {
        eprintln!("{s:?}");
    }
    assert!(last < 0.8 * first, "train MSE {first} → {last}");
    // The discriminator's cross-entropy is near chance (ln 3) or above: φ hides the condition.
    let ce = report.log.last().unwrap().disc_ce;
    assert!(ce > 0.5 * 3f64.ln(), "disc CE {ce}");
    assert!(
        std::fs::read_to_string(&report.loss_csv)
            .unwrap()
            .lines()
            .count()
            > 100
    );
    let png = std::fs::read(&report.loss_png).unwrap();
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 10_000,
        "{} bytes",
        png.len()
    );

    // The estimator's loader takes it, and the estimator runs with it.
    let mut phi = MlpBasis::load(&out, 8).unwrap();
    assert_eq!(phi.h(), 3);
    assert_eq!(phi.frame(), ForceFrame::Ned);
    let mut est_cfg = EstimatorConfig::default();
    est_cfg.neural_fly.weights_file = out.display().to_string();
    Estimator::new(VehicleParams::from_vehicle(&vehicle), est_cfg).unwrap();
    // Its validation scores came from that same file: φ·a beats the per-condition mean.
    for s in &report.scores {
        assert!(s.phi_mse < s.mean_mse, "{s:?}");
    }
    let _ = &mut phi;

    // A quadrotor cannot load an octocopter's φ: refused at load, naming the key.
    let err = MlpBasis::load(&out, 4).err().unwrap().to_string();
    assert!(
        err.contains("motor_count") && err.contains("phi.safetensors"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The surrogate's gradient equals finite differences of the explicit least-squares solve.
#[test]
fn gradient_through_the_least_squares_solve_is_exact() {
    let dev = Device::Cpu;
    let (k, h) = (12, 3);
    let phi0: Vec<f64> = (0..k * h)
        .map(|i| ((i * 7919 % 97) as f64 / 97.0) - 0.3)
        .collect();
    let y: Vec<f64> = (0..k * 3)
        .map(|i| ((i * 104729 % 89) as f64 / 89.0) * 2.0 - 1.0)
        .collect();
    let yt = Tensor::from_vec(y.clone(), (k, 3), &dev).unwrap();
    // loss(Φ) = Σ w ⊙ a(Φ), a fixed random weighting of a's entries.
    let w: Vec<f64> = (0..h * 3).map(|i| (i as f64 * 0.37).sin()).collect();
    let wt = Tensor::from_vec(w.clone(), (h, 3), &dev).unwrap();
    let loss_of = |p: &[f64]| -> f64 {
        let phi = nalgebra::DMatrix::from_row_slice(k, h, p);
        let ym = nalgebra::DMatrix::from_row_slice(k, 3, &y);
        let a = (phi.transpose() * &phi).try_inverse().unwrap() * phi.transpose() * ym;
        let wm = nalgebra::DMatrix::from_row_slice(h, 3, &w);
        a.component_mul(&wm).sum()
    };
    let var = Var::from_vec(phi0.clone(), (k, h), &dev).unwrap();
    let a = solve_a(var.as_tensor(), &yt, 1e9).unwrap();
    let loss = (a * &wt).unwrap().sum_all().unwrap();
    let grads = loss.backward().unwrap();
    let g = grads
        .get(var.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f64>()
        .unwrap();
    let mut worst: f64 = 0.0;
    for i in 0..k * h {
        let e = 1e-6;
        let (mut p, mut m) = (phi0.clone(), phi0.clone());
        p[i] += e;
        m[i] -= e;
        let fd = (loss_of(&p) - loss_of(&m)) / (2.0 * e);
        worst = worst.max((fd - g[i]).abs() / (1.0 + fd.abs()));
    }
    eprintln!("largest relative gradient error {worst:.2e}");
    assert!(worst < 1e-5, "{worst}");

    // And with the clip active the norm of a is the bound.
    let a = solve_a(var.as_tensor(), &yt, 0.1).unwrap();
    let n = a
        .sqr()
        .unwrap()
        .sum_all()
        .unwrap()
        .sqrt()
        .unwrap()
        .to_scalar::<f64>()
        .unwrap();
    assert!((n - 0.1).abs() < 1e-12, "{n}");
}
