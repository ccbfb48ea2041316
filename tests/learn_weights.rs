//! The trainer's side of the weights file (no `train` feature needed): what `nfft train`
//! writes, the estimator's loader reads back to the same function the trainer fitted (inputs
//! built and normalised by the trainer's code, inference by the estimator's), and a file
//! written for another vehicle or with the wrong h is refused at load.

use std::collections::BTreeMap;

use nalgebra::{UnitQuaternion, Vector3};
use nfft::estimate::basis::{Basis, BasisInput, ForceFrame, MlpBasis};
use nfft::learn::dataset::Row;
use nfft::learn::features::{InputLayout, Normalisation, DEFAULT_LAYOUT};
use nfft::learn::weights::{write, DenseLayer, PhiMetadata};
use nfft::model::MAX_MOTORS;
use nfft::sim::rng::Rng;

fn layer(rng: &mut Rng, inputs: usize, outputs: usize) -> DenseLayer {
    DenseLayer {
        inputs,
        outputs,
        weight: (0..inputs * outputs).map(|_| rng.normal() * 0.4).collect(),
        bias: (0..outputs).map(|_| rng.normal() * 0.1).collect(),
    }
}

fn row(rng: &mut Rng) -> Row {
    let mut pwm_us = [0.0; MAX_MOTORS];
    for p in pwm_us.iter_mut().take(8) {
        *p = 1400.0 + 300.0 * rng.uniform();
    }
    Row {
        time_us: 0,
        input: BasisInput {
            velocity_ned_mps: Vector3::new(rng.normal() * 4.0, rng.normal() * 4.0, rng.normal()),
            body_to_ned: UnitQuaternion::from_euler_angles(
                rng.normal() * 0.2,
                rng.normal() * 0.2,
                rng.normal(),
            ),
            motor_count: 8,
            thrust_fraction: [0.5; MAX_MOTORS],
            pwm_us,
        },
        force_body_n: Vector3::zeros(),
    }
}

/// The trainer's forward pass: its own input matrix and normalisation, then the layers.
fn trainer_phi(
    layers: &[DenseLayer],
    layout: &InputLayout,
    norm: &Normalisation,
    r: &Row,
) -> Vec<f64> {
    let mut x = layout.matrix(std::slice::from_ref(r));
    norm.apply(&mut x);
    for (k, l) in layers.iter().enumerate() {
        let mut y = l.bias.clone();
        for (o, yo) in y.iter_mut().enumerate() {
            let row = &l.weight[o * l.inputs..(o + 1) * l.inputs];
            *yo += row.iter().zip(&x).map(|(w, v)| w * v).sum::<f64>();
            if k + 1 < layers.len() {
                *yo = yo.max(0.0);
            }
        }
        x = y;
    }
    x.push(1.0);
    x
}

fn write_model(
    path: &std::path::Path,
    h_meta: usize,
    motors: usize,
) -> (Vec<DenseLayer>, InputLayout, Normalisation) {
    let mut rng = Rng::new(5);
    let layout = InputLayout::parse(DEFAULT_LAYOUT, 8).unwrap();
    assert_eq!(
        layout.width(),
        15,
        "the published 11 inputs grow to 15 on an octocopter"
    );
    let rows: Vec<Row> = (0..200).map(|_| row(&mut rng)).collect();
    let norm = Normalisation::fit(&layout.matrix(&rows), layout.width());
    let layers = vec![
        layer(&mut rng, 15, 50),
        layer(&mut rng, 50, 60),
        layer(&mut rng, 60, 50),
        layer(&mut rng, 50, 2),
    ];
    let meta = PhiMetadata {
        input_layout: layout.text.clone(),
        motor_count: motors,
        h: h_meta,
        output_frame: "ned",
        input_mean: norm.mean.clone(),
        input_std: norm.std.clone(),
        extra: BTreeMap::from([("seed".to_string(), "5".to_string())]),
    };
    write(path, &layers, &meta).unwrap();
    (layers, layout, norm)
}

#[test]
fn the_estimator_loads_what_the_trainer_wrote_and_computes_the_same_phi() {
    let path = std::env::temp_dir().join(format!(
        "nfft-learn-weights-{}.safetensors",
        std::process::id()
    ));
    let (layers, layout, norm) = write_model(&path, 3, 8);
    let mut phi = MlpBasis::load(&path, 8).unwrap();
    assert_eq!((phi.h(), phi.frame()), (3, ForceFrame::Ned));
    let mut rng = Rng::new(9);
    let mut worst: f64 = 0.0;
    for _ in 0..100 {
        let r = row(&mut rng);
        let want = trainer_phi(&layers, &layout, &norm, &r);
        let mut got = [0.0; 3];
        phi.eval(&r.input, &mut got);
        for (a, b) in want.iter().zip(got) {
            worst = worst.max((a - b).abs());
        }
    }
    assert!(worst < 1e-9, "trainer and estimator disagree by {worst}");

    // Trained for an octocopter: a quadrotor refuses it, naming the key and the file.
    let err = MlpBasis::load(&path, 4).err().unwrap().to_string();
    assert!(
        err.contains("motor_count")
            && err.contains("trained for 8")
            && err.contains(&path.display().to_string()),
        "{err}"
    );
    // Metadata h that does not match the last layer: refused.
    write_model(&path, 4, 8);
    let err = MlpBasis::load(&path, 8).err().unwrap().to_string();
    assert!(err.contains("last layer has 2 outputs"), "{err}");
    std::fs::remove_file(&path).ok();
}
