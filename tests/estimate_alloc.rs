//! The estimator's update allocates nothing (CONVENTIONS.md: hot paths size their workspaces at
//! construction). A counting global allocator watches every update of a failure flight, with
//! the analytic basis, rpm fusion and the continuous law.

#![allow(clippy::needless_range_loop)]

mod estimate_support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use estimate_support::{config, vehicle, Flight, Scenario};
use nfft::estimate::config::EffectivenessMethod;
use nfft::estimate::Estimator;

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
        ALLOCATIONS.store(0, Ordering::Relaxed);
        COUNTING.store(true, Ordering::Relaxed);
        for s in &samples {
            std::hint::black_box(est.update(s));
        }
        COUNTING.store(false, Ordering::Relaxed);
        let n = ALLOCATIONS.load(Ordering::Relaxed);
        assert_eq!(
            n,
            0,
            "{method:?}: {n} allocations over {} samples",
            samples.len()
        );
    }
}
