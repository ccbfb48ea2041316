//! `allocation_solve_us`: one checked max-authority allocation step (eq. 32 on clarabel, eq. 33,
//! all checks) for the paper's octocopter, cycling through nominal and every single failure.

use super::{time_us, Report};
use crate::allocate::reference_frames::{paper_octocopter, with_effectiveness};
use crate::allocate::{Allocator, AllocatorSettings, MaxAuthority, ProgramSettings};

pub fn run(report: &mut Report) {
    let b0 = paper_octocopter();
    let settings = ProgramSettings {
        hover_throttle: 9.4 * 9.80665 / 240.0,
        ..ProgramSettings::default()
    };
    let program = match MaxAuthority::new(&b0, settings) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("allocation bench skipped: {e}");
            return;
        }
    };
    let nominal = program.nominal().clone();
    let mut alloc = Allocator::new(program, Some(nominal), AllocatorSettings::default());
    let mut cases = vec![b0.clone()];
    for f in 0..8 {
        let mut eta = [1.0; 8];
        eta[f] = 0.0;
        cases.push(with_effectiveness(&b0, &eta));
    }
    let mut k = 0;
    let stats = time_us(2000, || {
        let d = alloc.step(&cases[k % cases.len()]);
        std::hint::black_box(d);
        k += 1;
    });
    report.insert_stats("allocation_solve_us", stats);
}
