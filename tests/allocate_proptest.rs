//! Random actuation matrices: the checked allocator never panics and never hands on a
//! non-finite matrix, whatever B it is given.

use nfft::allocate::reference_frames::{paper_octocopter, quad_x};
use nfft::allocate::{
    ActuationMatrix, Allocator, AllocatorSettings, BaselineSettings, Decision, MaxAuthority,
    Method, ProgramSettings, PseudoInverse, Px4Reinvert, SignTranspose,
};
use proptest::prelude::*;

fn assert_sane<M: Method>(alloc: &Allocator<M>, decision: Decision) {
    if let Some(cur) = alloc.current() {
        assert!(
            cur.a.iter().all(|v| v.is_finite()),
            "{}: non-finite matrix in force after {decision:?}",
            alloc.method().name()
        );
        assert!(cur.report.max_residual <= 1e-6);
    }
    if decision.is_new() {
        assert!(alloc.current().is_some());
    }
}

fn perturbed(b0: &ActuationMatrix, eta: &[f64], noise: &[f64], gain: f64) -> ActuationMatrix {
    let mut b = b0.clone();
    for i in 0..b.ncols() {
        for r in 0..4 {
            b[(r, i)] = gain
                * (b0[(r, i)] * eta[i] + noise[r * b.ncols() + i] * b0[(r, i)].abs().max(1e-3));
        }
    }
    b
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, .. ProptestConfig::default() })]

    #[test]
    fn octocopter_random_effectiveness_and_noise(
        eta in prop::collection::vec(prop_oneof![Just(0.0), Just(1.0), 0.0..1.0f64], 8),
        noise in prop::collection::vec(-0.3..0.3f64, 32),
        gain in prop_oneof![Just(1.0), 1e-6..1e3f64],
    ) {
        let b0 = paper_octocopter();
        let program = MaxAuthority::new(&b0, ProgramSettings { hover_throttle: 0.384, ..ProgramSettings::default() }).unwrap();
        let nominal = program.nominal().clone();
        let mut alloc = Allocator::new(program, Some(nominal), AllocatorSettings::default());
        let d0 = alloc.step(&b0);
        prop_assert_eq!(d0, Decision::Applied);
        let b = perturbed(&b0, &eta, &noise, gain);
        let d = alloc.step(&b);
        assert_sane(&alloc, d);
        let settings = BaselineSettings { hover_thrust_n: 92.2, max_condition: 1e4 };
        let mut px4 = Allocator::new(Px4Reinvert::new(&b0, settings, 0.5), None, AllocatorSettings::default());
        let d = px4.step(&b);
        assert_sane(&px4, d);
    }

    #[test]
    fn arbitrary_matrices_never_panic(
        entries in prop::collection::vec(prop_oneof![-100.0..100.0f64, Just(0.0), Just(f64::NAN), Just(f64::INFINITY), Just(1e-300), Just(1e300)], 16),
    ) {
        let b0 = quad_x();
        let b = ActuationMatrix::from_column_slice(&entries);
        let settings = BaselineSettings { hover_thrust_n: 20.0, max_condition: 1e4 };
        let program = MaxAuthority::new(&b0, ProgramSettings::default()).unwrap();
        let nominal = program.nominal().clone();
        let mut lp = Allocator::new(program, Some(nominal.clone()), AllocatorSettings::default());
        let mut pinv = Allocator::new(PseudoInverse::new(&b0, settings), Some(nominal.clone()), AllocatorSettings::default());
        let mut sign = Allocator::new(SignTranspose::new(&b0, settings), Some(nominal.clone()), AllocatorSettings::default());
        let mut px4 = Allocator::new(Px4Reinvert::new(&b0, settings, 0.5), Some(nominal), AllocatorSettings::default());
        let d = lp.step(&b); assert_sane(&lp, d);
        let d = pinv.step(&b); assert_sane(&pinv, d);
        let d = sign.step(&b); assert_sane(&sign, d);
        let d = px4.step(&b); assert_sane(&px4, d);
        // And a construction from garbage fails cleanly instead of panicking.
        let _ = MaxAuthority::new(&b, ProgramSettings::default());
    }
}
