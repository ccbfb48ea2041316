//! A loaded machine for the tests of issue 21: busy threads on every core, bounded in time.
//!
//! The busy threads and the processes under test both run at nice 19. Among themselves they
//! compete as equals, so the process under test gets a fraction of a core, as on a machine
//! that is busy compiling; everything else on the host (other people's work) still comes first,
//! so the load is felt by the test alone.

#![allow(dead_code)]

use std::hint::black_box;
use std::os::unix::process::CommandExt;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Lowest scheduling priority for the calling thread (Linux nice is per thread).
fn lowest_priority() {
    // SAFETY: setpriority only reads its integer arguments; 0 names the calling thread.
    unsafe {
        libc::setpriority(libc::PRIO_PROCESS, 0, 19);
    }
}

/// A command that starts at nice 19, like the busy threads, so the two compete as equals.
pub fn niced(program: &str) -> Command {
    let mut c = Command::new(program);
    // SAFETY: the closure only makes one async-signal-safe system call before exec.
    unsafe {
        c.pre_exec(|| {
            libc::setpriority(libc::PRIO_PROCESS, 0, 19);
            Ok(())
        });
    }
    c
}

pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(2, |n| n.get())
}

/// Threads that spin until stopped or until `at_most` has passed, whichever comes first, so a
/// test that fails or hangs does not leave the machine loaded.
pub struct BusyCores {
    stop: Arc<AtomicBool>,
    deadline: Instant,
    threads: Vec<JoinHandle<u64>>,
}

impl BusyCores {
    pub fn start(per_core: usize, at_most: Duration) -> BusyCores {
        let stop = Arc::new(AtomicBool::new(false));
        let deadline = Instant::now() + at_most;
        let threads = (0..cores() * per_core.max(1))
            .map(|k| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    lowest_priority();
                    let mut x = k as u64 | 1;
                    let mut rounds = 0u64;
                    while !stop.load(Ordering::Relaxed) && Instant::now() < deadline {
                        for _ in 0..10_000 {
                            x = black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                        }
                        rounds += 1;
                    }
                    rounds
                })
            })
            .collect();
        BusyCores {
            stop,
            deadline,
            threads,
        }
    }

    pub fn threads(&self) -> usize {
        self.threads.len()
    }

    /// Whether the load is still on (its time bound not reached).
    pub fn on(&self) -> bool {
        Instant::now() < self.deadline && !self.stop.load(Ordering::Relaxed)
    }

    /// Stops the threads; the spin rounds they did (10⁴ multiply-adds each).
    pub fn stop(mut self) -> u64 {
        self.halt()
    }

    fn halt(&mut self) -> u64 {
        self.stop.store(true, Ordering::Relaxed);
        self.threads.drain(..).map(|t| t.join().unwrap_or(0)).sum()
    }
}

impl Drop for BusyCores {
    fn drop(&mut self) {
        self.halt();
    }
}
