//! A counting global allocator for the "allocates nothing per update" tests.
//!
//! Counts per thread, and only inside `count`, so tests running side by side in one binary (and
//! the harness) do not count each other. Include with `mod alloc_counter;`: the
//! `#[global_allocator]` below then serves that whole test binary.
#![allow(dead_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn note() {
    if COUNTING.try_with(|c| c.get()).unwrap_or(false) {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Heap allocations (and reallocations) `f` makes on this thread.
pub fn count<R>(f: impl FnOnce() -> R) -> (usize, R) {
    start();
    let r = f();
    (stop(), r)
}

/// Starts counting on this thread (for code that cannot be wrapped in a closure).
pub fn start() {
    ALLOCATIONS.with(|n| n.set(0));
    COUNTING.with(|c| c.set(true));
}

/// Stops counting and returns what was counted since `start`.
pub fn stop() -> usize {
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.with(|n| n.get())
}
