//! Acceptance of issue 3 for the max-authority program (eq. 32–33) and its checks.

use nfft::allocate::reference_frames::{hexa_x, paper_octocopter, quad_x, with_effectiveness};
use nfft::allocate::{
    ActuationMatrix, AllocationMatrix, Allocator, AllocatorSettings, Anchor, Axis, Decision,
    Deviation, MaxAuthority, Method, ProgramSettings, Rejection,
};

/// Hover thrust fraction of the paper's 9.4 kg octocopter on 8 × 30 N motors.
const OCTO_H: f64 = 9.4 * 9.80665 / 240.0;

fn octo_allocator() -> Allocator<MaxAuthority> {
    octo_allocator_with(Deviation::L1)
}

fn octo_allocator_with(deviation: Deviation) -> Allocator<MaxAuthority> {
    octo_allocator_anchored(deviation, Anchor::Throttle)
}

fn octo_allocator_anchored(deviation: Deviation, anchor: Anchor) -> Allocator<MaxAuthority> {
    let b0 = paper_octocopter();
    let program = MaxAuthority::new(
        &b0,
        ProgramSettings {
            hover_throttle: OCTO_H,
            deviation,
            anchor,
            ..ProgramSettings::default()
        },
    )
    .unwrap();
    let nominal = program.nominal().clone();
    Allocator::new(program, Some(nominal), AllocatorSettings::default())
}

fn max_residual(b: &ActuationMatrix, a: &AllocationMatrix, skip: Option<Axis>) -> f64 {
    let ba = b * a;
    let mut worst = 0.0f64;
    for r in 0..4 {
        for c in 0..4 {
            if skip.map(Axis::index) == Some(r) || skip.map(Axis::index) == Some(c) {
                continue;
            }
            let target = if r == c { 1.0 } else { 0.0 };
            worst = worst.max((ba[(r, c)] - target).abs());
        }
    }
    worst
}

/// Independent of `checks`: the u's at every vertex of the envelope, recomputed here.
fn envelope_u_range(
    a: &AllocationMatrix,
    env: &nfft::allocate::Envelope,
    skip: Option<Axis>,
) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut wrenches = vec![[env.thrust_max_n, 0.0, 0.0, 0.0]];
    for j in 0..3 {
        if skip.map(Axis::index) == Some(j + 1) {
            continue;
        }
        for s in [1.0, -1.0] {
            let mut w = [env.hover_thrust_n, 0.0, 0.0, 0.0];
            w[j + 1] = s * env.torque_nm[j];
            wrenches.push(w);
        }
    }
    for w in wrenches {
        for i in 0..a.nrows() {
            let u: f64 = (0..4).map(|c| a[(i, c)] * w[c]).sum();
            lo = lo.min(u);
            hi = hi.max(u);
        }
    }
    (lo, hi)
}

#[test]
fn nominal_octocopter_equals_sign_of_b_transpose_up_to_eq33_scaling() {
    let b0 = paper_octocopter();
    let mut alloc = octo_allocator();
    assert_eq!(alloc.step(&b0), Decision::Applied);
    let a = &alloc.current().unwrap().a;
    for c in 0..4 {
        // The eq. 33 scale of column c is 1 / (B0·sign(B0ᵀ))_cc.
        let mut scale = 0.0;
        for i in 0..8 {
            scale +=
                b0[(c, i)] * b0[(c, i)].signum() * if b0[(c, i)].abs() > 1e-12 { 1.0 } else { 0.0 };
        }
        for i in 0..8 {
            let sign = if b0[(c, i)].abs() > 1e-12 {
                b0[(c, i)].signum()
            } else {
                0.0
            };
            let expected = sign / scale;
            let rel = (a[(i, c)] - expected).abs() * scale;
            assert!(
                rel < 1e-6,
                "motor {} column {c}: {} vs sign/scale {} (rel {rel:e})",
                i + 1,
                a[(i, c)],
                expected
            );
        }
    }
    assert!(max_residual(&b0, a, None) <= 1e-6);
}

#[test]
fn every_single_and_double_octocopter_failure_is_checked_or_drops_an_axis() {
    all_single_and_double_failures(Deviation::L1);
}

#[test]
fn the_squared_frobenius_variant_passes_the_same_acceptance() {
    all_single_and_double_failures(Deviation::SquaredFrobenius);
    let b0 = paper_octocopter();
    let mut alloc = octo_allocator_with(Deviation::SquaredFrobenius);
    assert_eq!(alloc.step(&b0), Decision::Applied);
}

#[test]
fn the_hover_thrust_anchor_passes_the_same_acceptance() {
    all_single_and_double_failures_anchored(Deviation::L1, Anchor::HoverThrust);
    // Nominal: identical to the paper's form, so again sign(Bᵀ) up to scaling.
    let b0 = paper_octocopter();
    let mut paper = octo_allocator();
    let mut anchored = octo_allocator_anchored(Deviation::L1, Anchor::HoverThrust);
    assert_eq!(paper.step(&b0), Decision::Applied);
    assert_eq!(anchored.step(&b0), Decision::Applied);
    let d = (&paper.current().unwrap().a - &anchored.current().unwrap().a)
        .abs()
        .max();
    assert!(d < 1e-8, "nominal differs by {d:e}");
    // Outboard failure: every torque vertex sits at the nominal hover thrust.
    let mut eta = [1.0; 8];
    eta[2] = 0.0;
    assert_eq!(
        anchored.step(&with_effectiveness(&b0, &eta)),
        Decision::Applied
    );
    assert_eq!(anchored.method().last_anchor(), Anchor::HoverThrust);
    let hover = anchored.current().unwrap().envelope.hover_thrust_n;
    assert!(
        (hover - OCTO_H * 240.0).abs() < 1e-6,
        "hover vertex at {hover} N"
    );
}

fn all_single_and_double_failures(deviation: Deviation) {
    all_single_and_double_failures_anchored(deviation, Anchor::Throttle);
}

fn all_single_and_double_failures_anchored(deviation: Deviation, anchor: Anchor) {
    let b0 = paper_octocopter();
    let mut cases = Vec::new();
    for i in 0..8 {
        cases.push(vec![i]);
    }
    for i in 0..8 {
        for j in i + 1..8 {
            cases.push(vec![i, j]);
        }
    }
    assert_eq!(cases.len(), 36);
    let (mut applied, mut dropped, mut refused) = (0, 0, 0);
    for failed in &cases {
        let mut alloc = octo_allocator_anchored(deviation, anchor);
        let mut eta = [1.0; 8];
        for &f in failed {
            eta[f] = 0.0;
        }
        let b = with_effectiveness(&b0, &eta);
        let decision = alloc.step(&b);
        let motors: Vec<usize> = failed.iter().map(|f| f + 1).collect();
        match decision {
            Decision::Applied | Decision::DroppedAxis(_) => {
                let cur = alloc.current().unwrap();
                let skip = cur.dropped;
                let r = max_residual(&b, &cur.a, skip);
                let (lo, hi) = envelope_u_range(&cur.a, &cur.envelope, skip);
                assert!(r <= 1e-6, "motors {motors:?}: max |B·A − I| = {r:e}");
                assert!(
                    lo >= -1e-6 && hi <= 1.0 + 1e-6,
                    "motors {motors:?}: u over envelope in [{lo}, {hi}]"
                );
                assert!(cur.a.iter().all(|v| v.is_finite()));
                if matches!(decision, Decision::Applied) {
                    applied += 1;
                    assert!(cur.envelope.torque_nm.iter().all(|t| *t > 0.0));
                } else {
                    dropped += 1;
                    assert_eq!(decision, Decision::DroppedAxis(Axis::Yaw));
                    assert!(cur.a.column(3).iter().all(|v| *v == 0.0));
                }
                println!(
                    "failed {motors:?}: {decision:?} residual {r:.1e} u∈[{lo:.3},{hi:.3}] thrust {:.1} N roll {:.2} pitch {:.2} yaw {:.3} N·m",
                    cur.envelope.thrust_max_n, cur.envelope.torque_nm[0], cur.envelope.torque_nm[1], cur.envelope.torque_nm[2]
                );
            }
            Decision::KeptLastGood(_) => {
                unreachable!("a fresh allocator has no last good allocation")
            }
            Decision::NoAllocation(r) => {
                // Only an explicit loss of control may refuse.
                assert!(
                    matches!(r, Rejection::Uncontrollable { .. }),
                    "motors {motors:?}: {r}"
                );
                refused += 1;
                println!("failed {motors:?}: refused: {r}");
            }
        }
    }
    println!("applied {applied}, dropped an axis {dropped}, refused {refused}");
    assert_eq!(applied + dropped + refused, 36);
    // Every single failure of this octocopter keeps all four axes.
    assert!(applied >= 8);
}

#[test]
fn single_failures_keep_all_axes_on_the_octocopter() {
    let b0 = paper_octocopter();
    for f in 0..8 {
        let mut alloc = octo_allocator();
        let mut eta = [1.0; 8];
        eta[f] = 0.0;
        assert_eq!(
            alloc.step(&with_effectiveness(&b0, &eta)),
            Decision::Applied,
            "motor {}",
            f + 1
        );
    }
}

#[test]
fn quad_x_with_one_motor_out_reports_yaw_not_controllable() {
    let b0 = quad_x();
    let program = MaxAuthority::new(
        &b0,
        ProgramSettings {
            hover_throttle: 0.5,
            ..ProgramSettings::default()
        },
    )
    .unwrap();
    let nominal = program.nominal().clone();
    let mut alloc = Allocator::new(program, Some(nominal), AllocatorSettings::default());
    assert_eq!(alloc.step(&b0), Decision::Applied);
    for f in 0..4 {
        let mut eta = [1.0; 4];
        eta[f] = 0.0;
        let b = with_effectiveness(&b0, &eta);
        let decision = alloc.step(&b);
        match decision {
            Decision::DroppedAxis(Axis::Yaw) => {
                let cur = alloc.current().unwrap();
                assert_eq!(cur.dropped, Some(Axis::Yaw));
                assert!(cur.a.column(3).iter().all(|v| *v == 0.0));
                assert!(max_residual(&b, &cur.a, Some(Axis::Yaw)) <= 1e-6);
                let (lo, hi) = envelope_u_range(&cur.a, &cur.envelope, Some(Axis::Yaw));
                assert!(lo >= -1e-6 && hi <= 1.0 + 1e-6);
                println!(
                    "quad motor {} out: yaw dropped, yaw coupling {:.4} N·m per unit",
                    f + 1,
                    cur.report.yaw_coupling
                );
            }
            Decision::KeptLastGood(
                r @ Rejection::Uncontrollable {
                    yaw_given_up: true, ..
                },
            ) => {
                // Yaw lost first, and then no static hover with two-sided roll and pitch is
                // left (u ≥ 0 pins the motor opposite the failed one to zero): refused, and
                // the matrix in force is still the last good one.
                assert_eq!(alloc.current().unwrap().dropped, None);
                assert!(r.to_string().contains("yaw is not controllable"), "{r}");
                println!("quad motor {} out: refused: {r}", f + 1);
            }
            other => panic!(
                "quad motor {} out: expected yaw dropped, got {other:?}",
                f + 1
            ),
        }
    }
}

#[test]
fn hexa_x_single_failures_give_checked_allocations() {
    let b0 = hexa_x();
    let program = MaxAuthority::new(
        &b0,
        ProgramSettings {
            hover_throttle: 0.5,
            ..ProgramSettings::default()
        },
    )
    .unwrap();
    let nominal = program.nominal().clone();
    let mut alloc = Allocator::new(program, Some(nominal), AllocatorSettings::default());
    for f in 0..6 {
        let mut eta = [1.0; 6];
        eta[f] = 0.0;
        let b = with_effectiveness(&b0, &eta);
        let d = alloc.step(&b);
        println!("hexa motor {} out: {d:?}", f + 1);
        assert!(d.is_new(), "hexa motor {} out: {d:?}", f + 1);
        let cur = alloc.current().unwrap();
        assert!(max_residual(&b, &cur.a, cur.dropped) <= 1e-6);
    }
}

#[test]
fn bad_input_keeps_the_last_good_allocation_and_says_why() {
    let b0 = paper_octocopter();
    let mut alloc = octo_allocator();
    assert_eq!(alloc.step(&b0), Decision::Applied);
    let good = alloc.current().unwrap().a.clone();

    let mut nan = b0.clone();
    nan[(2, 5)] = f64::NAN;
    match alloc.step(&nan) {
        Decision::KeptLastGood(Rejection::NonFiniteInput {
            row: 2, motor: 5, ..
        }) => {}
        d => panic!("NaN input: {d:?}"),
    }
    assert_eq!(alloc.current().unwrap().a, good);

    let wrong = ActuationMatrix::zeros(6);
    assert!(matches!(
        alloc.step(&wrong),
        Decision::KeptLastGood(Rejection::WrongMotorCount {
            expected: 8,
            got: 6
        })
    ));

    let dead = ActuationMatrix::zeros(8);
    assert!(matches!(
        alloc.step(&dead),
        Decision::KeptLastGood(Rejection::Uncontrollable { .. })
    ));
    assert_eq!(alloc.current().unwrap().a, good);
}

#[test]
fn solver_iteration_limit_keeps_the_last_good_allocation() {
    let b0 = paper_octocopter();
    let settings = ProgramSettings {
        hover_throttle: OCTO_H,
        ..ProgramSettings::default()
    };
    // The allocation a fresh program gives at B0: what must stay in force.
    let mut reference = MaxAuthority::new(&b0, settings).unwrap();
    let mut nominal_a = AllocationMatrix::zeros(8);
    reference.solve(&b0, &mut nominal_a).unwrap();

    let program = MaxAuthority::new(&b0, settings).unwrap();
    let nominal = program.nominal().clone();
    let mut alloc = Allocator::new(program, Some(nominal), AllocatorSettings::default());
    assert_eq!(alloc.step(&b0), Decision::Applied);
    // One interior-point iteration cannot converge.
    alloc
        .method_mut()
        .set_limits(1, settings.time_limit_s)
        .unwrap();
    let mut eta = [1.0; 8];
    eta[2] = 0.0;
    match alloc.step(&with_effectiveness(&b0, &eta)) {
        Decision::KeptLastGood(Rejection::Solver(nfft::allocate::ProgramError::MaxIterations)) => {}
        d => panic!("expected the iteration limit to keep the last good allocation, got {d:?}"),
    }
    assert_eq!(alloc.current().unwrap().a, nominal_a);
}

#[test]
fn solver_time_limit_keeps_the_last_good_allocation() {
    let b0 = paper_octocopter();
    let program = MaxAuthority::new(
        &b0,
        ProgramSettings {
            hover_throttle: OCTO_H,
            ..ProgramSettings::default()
        },
    )
    .unwrap();
    let nominal = program.nominal().clone();
    let mut alloc = Allocator::new(program, Some(nominal), AllocatorSettings::default());
    assert_eq!(alloc.step(&b0), Decision::Applied);
    let good = alloc.current().unwrap().a.clone();
    // A time limit no solve can meet: clarabel stops with MaxTime.
    alloc.method_mut().set_limits(100, 1e-9).unwrap();
    let mut eta = [1.0; 8];
    eta[5] = 0.0;
    match alloc.step(&with_effectiveness(&b0, &eta)) {
        Decision::KeptLastGood(Rejection::Solver(nfft::allocate::ProgramError::Timeout)) => {}
        d => panic!("expected a timeout, got {d:?}"),
    }
    assert_eq!(alloc.current().unwrap().a, good);
    // No wall-clock limit again: the next step solves.
    alloc.method_mut().set_limits(100, f64::INFINITY).unwrap();
    assert_eq!(
        alloc.step(&with_effectiveness(&b0, &eta)),
        Decision::Applied
    );
}

#[test]
fn set_up_ignores_a_wall_clock_limit_no_solve_could_meet() {
    // Issue 21: a busy machine at boot must not be why there is no allocator. A limit of 1 ns
    // stands for any machine too slow for the limit: set-up still solves Ā0 and A0 ...
    let b0 = paper_octocopter();
    let bounded = ProgramSettings {
        hover_throttle: OCTO_H,
        time_limit_s: 1e-9,
        ..ProgramSettings::default()
    };
    let program = MaxAuthority::new(&b0, bounded).expect("set-up has no wall-clock limit");
    let unbounded = MaxAuthority::new(
        &b0,
        ProgramSettings {
            time_limit_s: f64::INFINITY,
            ..bounded
        },
    )
    .unwrap();
    assert_eq!(program.nominal(), unbounded.nominal());
    assert_eq!(program.settings().time_limit_s, 1e-9);
    // ... and the limit applies from the first step on, as a flight's budget would.
    let nominal = program.nominal().clone();
    let mut alloc = Allocator::new(program, Some(nominal), AllocatorSettings::default());
    let mut eta = [1.0; 8];
    eta[5] = 0.0;
    assert_eq!(
        alloc.step(&with_effectiveness(&b0, &eta)),
        Decision::NoAllocation(Rejection::Solver(nfft::allocate::ProgramError::Timeout))
    );
}

#[test]
fn the_default_solve_has_no_wall_clock_limit_and_bad_limits_are_refused() {
    assert_eq!(ProgramSettings::default().time_limit_s, f64::INFINITY);
    let b0 = paper_octocopter();
    for (iterations, seconds) in [(0, f64::INFINITY), (100, 0.0), (100, -1.0), (100, f64::NAN)] {
        let settings = ProgramSettings {
            max_iterations: iterations,
            time_limit_s: seconds,
            ..ProgramSettings::default()
        };
        assert!(
            matches!(
                MaxAuthority::new(&b0, settings),
                Err(Rejection::Solver(nfft::allocate::ProgramError::Settings(_)))
            ),
            "{iterations} iterations, {seconds} s"
        );
        let mut program = MaxAuthority::new(&b0, ProgramSettings::default()).unwrap();
        assert!(program.set_limits(iterations, seconds).is_err());
    }
}

#[test]
fn a_wrong_sized_output_is_refused_not_a_panic() {
    use nfft::allocate::{BaselineSettings, PseudoInverse, Px4Reinvert, SignTranspose};
    let b0 = paper_octocopter();
    let s = BaselineSettings {
        hover_thrust_n: 92.2,
        max_condition: 1e4,
    };
    let mut wrong = AllocationMatrix::zeros(6);
    let mut lp = MaxAuthority::new(&b0, ProgramSettings::default()).unwrap();
    let methods: [&mut dyn Method; 4] = [
        &mut lp,
        &mut PseudoInverse::new(&b0, s),
        &mut SignTranspose::new(&b0, s),
        &mut Px4Reinvert::new(&b0, s, 0.5),
    ];
    for m in methods {
        assert!(matches!(
            m.solve(&b0, &mut wrong),
            Err(Rejection::WrongMotorCount {
                expected: 8,
                got: 6
            })
        ));
    }
}
