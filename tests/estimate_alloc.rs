//! The estimator's update allocates nothing (CONVENTIONS.md: hot paths size their workspaces at
//! construction). A counting global allocator watches every update of a failure flight, with
//! the analytic basis, rpm fusion and the continuous law.

#![allow(clippy::needless_range_loop)]

mod alloc_counter;
mod estimate_support;

use estimate_support::{config, vehicle, Flight, Scenario};
use nfft::estimate::config::EffectivenessMethod;
use nfft::estimate::Estimator;

use alloc_counter::{start, stop};

fn mlp() -> nfft::estimate::basis::MlpBasis {
    use nfft::estimate::safetensors::{Safetensors, Tensor};
    let layers = [15usize, 50, 60, 50, 2];
    let mut st = Safetensors::default();
    for k in 0..layers.len() - 1 {
        let (i, o) = (layers[k], layers[k + 1]);
        let w = (0..o * i)
            .map(|j| ((j * 7919 % 113) as f64 / 113.0 - 0.5) * 0.3)
            .collect();
        st.tensors.insert(
            format!("phi.{k}.weight"),
            Tensor {
                shape: vec![o, i],
                data: w,
            },
        );
        st.tensors.insert(
            format!("phi.{k}.bias"),
            Tensor {
                shape: vec![o],
                data: vec![0.01; o],
            },
        );
    }
    for (k, v) in [
        ("format", "nfft-phi-v1"),
        ("input_layout", "v_ned,q_wxyz,pwm_div_1000"),
        ("h", "3"),
        ("motor_count", "8"),
        ("output_frame", "ned"),
    ] {
        st.metadata.insert(k.into(), v.into());
    }
    nfft::estimate::basis::MlpBasis::from_safetensors(&st, 8).unwrap()
}

#[test]
fn updates_with_a_trained_format_phi_allocate_nothing() {
    let mut est = Estimator::with_basis(vehicle(), config(), Box::new(mlp())).unwrap();
    let mut sc = Scenario::forward(12).with_failure(3.0, 2, 0.0);
    sc.pwm = true;
    sc.duration_s = 5.0;
    let samples: Vec<_> = Flight::new(sc).map(|e| e.sample).collect();
    start();
    for s in &samples {
        std::hint::black_box(est.update(s));
    }
    assert_eq!(stop(), 0);
}

#[test]
fn the_counter_sees_an_allocation() {
    start();
    let v = std::hint::black_box(vec![1u8; 64]);
    let n = stop();
    drop(v);
    assert!(n >= 1, "counting allocator saw {n} allocations");
}

#[test]
fn updates_allocate_nothing() {
    for method in [
        EffectivenessMethod::L1Exact,
        EffectivenessMethod::Continuous,
    ] {
        let mut cfg = config();
        cfg.effectiveness.method = method;
        let mut est = Estimator::new(vehicle(), cfg).unwrap();
        let mut sc = Scenario::forward(11).with_failure(3.0, 5, 0.0);
        sc.rpm = true;
        sc.duration_s = 5.0;
        // Generate first: the generator allocates, the estimator must not.
        let samples: Vec<_> = Flight::new(sc).map(|e| e.sample).collect();
        start();
        for s in &samples {
            std::hint::black_box(est.update(s));
        }
        let n = stop();
        assert_eq!(
            n,
            0,
            "{method:?}: {n} allocations over {} samples",
            samples.len()
        );
    }
}
