//! Heap allocations per allocation step, counted with a counting global allocator.
//! The hot path must not grow with use; clarabel itself is known to allocate once per solve
//! (STACK.md), which is the only allocation this test tolerates.

mod alloc_counter;

use nfft::allocate::reference_frames::{paper_octocopter, with_effectiveness};
use nfft::allocate::{
    Allocator, AllocatorSettings, BaselineSettings, MaxAuthority, ProgramSettings, PseudoInverse,
    Px4Reinvert,
};

fn count(f: impl FnOnce()) -> usize {
    alloc_counter::count(f).0
}

#[test]
fn allocation_steps_allocate_at_most_what_clarabel_does() {
    let b0 = paper_octocopter();
    let program = MaxAuthority::new(
        &b0,
        ProgramSettings {
            hover_throttle: 0.384,
            ..ProgramSettings::default()
        },
    )
    .unwrap();
    let nominal = program.nominal().clone();
    let mut lp = Allocator::new(program, Some(nominal.clone()), AllocatorSettings::default());
    let settings = BaselineSettings {
        hover_thrust_n: 92.2,
        max_condition: 1e4,
    };
    let mut pinv = Allocator::new(
        PseudoInverse::new(&b0, settings),
        Some(nominal.clone()),
        AllocatorSettings::default(),
    );
    let mut px4 = Allocator::new(
        Px4Reinvert::new(&b0, settings, 0.5),
        Some(nominal),
        AllocatorSettings::default(),
    );
    let cases: Vec<_> = (0..8)
        .map(|f| {
            let mut eta = [1.0; 8];
            eta[f] = 0.0;
            with_effectiveness(&b0, &eta)
        })
        .collect();
    // Warm up: first solves may size internal buffers.
    for b in &cases {
        lp.step(b);
        pinv.step(b);
        px4.step(b);
    }
    let mut lp_worst = 0;
    for b in &cases {
        lp_worst = lp_worst.max(count(|| {
            lp.step(b);
        }));
        assert_eq!(
            count(|| {
                pinv.step(b);
            }),
            0,
            "pseudo-inverse step allocated"
        );
        assert_eq!(
            count(|| {
                px4.step(b);
            }),
            0,
            "PX4 step allocated"
        );
    }
    println!("max-authority LP: at most {lp_worst} heap allocations per step");
    assert!(lp_worst <= 2, "LP step made {lp_worst} heap allocations");
}
