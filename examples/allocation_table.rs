//! Prints the table of docs/allocation.md: for the paper's octocopter, the largest roll, pitch
//! and yaw moment each allocation can command at hover thrust, nominal and under each single
//! motor failure, for the max-authority LP (eq. 32–33), the pseudo-inverse and PX4's
//! zero-and-reinvert. Run: `cargo run --release --example allocation_table`.

use nfft::allocate::reference_frames::{paper_octocopter, with_effectiveness};
use nfft::allocate::{
    attainable, AllocationMatrix, Anchor, Axis, BaselineSettings, CheckSettings, MaxAuthority,
    Method, ProgramSettings, PseudoInverse, Px4Reinvert,
};

const MASS_KG: f64 = 9.4;
const G: f64 = 9.80665;

fn cell(method: &mut dyn Method, b: &nfft::allocate::ActuationMatrix, hover_n: f64) -> String {
    let mut a = AllocationMatrix::zeros(b.ncols());
    match method.solve(b, &mut a) {
        Err(e) => format!("refused: {e}"),
        Ok(solved) => {
            let reach = attainable(&a, hover_n, CheckSettings::default().bound_tolerance);
            if !reach.thrust_feasible {
                return "hover thrust out of [0,1]".to_string();
            }
            let f = |axis: Axis| {
                if solved.dropped == Some(axis) {
                    "dropped".to_string()
                } else {
                    format!("{:.2}", reach.symmetric_nm(axis))
                }
            };
            format!(
                "{} / {} / {}; {:.0} N",
                f(Axis::Roll),
                f(Axis::Pitch),
                f(Axis::Yaw),
                solved.envelope.thrust_max_n
            )
        }
    }
}

fn main() {
    let b0 = paper_octocopter();
    let total_n: f64 = b0.row(0).iter().sum();
    let hover_n = MASS_KG * G;
    let h = hover_n / total_n;
    let settings = ProgramSettings {
        hover_throttle: h,
        anchor: Anchor::Throttle,
        ..ProgramSettings::default()
    };
    let mut lp = MaxAuthority::new(&b0, settings).expect("nominal program");
    let mut anchored = MaxAuthority::new(
        &b0,
        ProgramSettings {
            anchor: Anchor::HoverThrust,
            ..settings
        },
    )
    .expect("nominal program");
    let baseline = BaselineSettings {
        hover_thrust_n: hover_n,
        max_condition: ProgramSettings::default().max_condition,
    };
    let mut pinv = PseudoInverse::new(&b0, baseline);
    let mut px4 = Px4Reinvert::new(&b0, baseline, 0.5);

    println!("Hover thrust {hover_n:.1} N (9.4 kg), h = {h:.3}. Each cell: roll / pitch / yaw moment in N·m,");
    println!("the smaller of the two signs, with every motor command in [0, 1] at hover thrust; then the");
    println!("largest collective thrust the allocation reaches with zero torque.");
    println!();
    println!("| failed motor | LP, eq. 32 as written | LP anchored at hover thrust | pseudo-inverse | PX4 zero-and-reinvert |");
    println!("|---|---|---|---|---|");
    for failed in 0..=8 {
        let (label, b) = if failed == 0 {
            ("none".to_string(), b0.clone())
        } else {
            let mut eta = [1.0; 8];
            eta[failed - 1] = 0.0;
            (format!("{failed}"), with_effectiveness(&b0, &eta))
        };
        println!(
            "| {label} | {} | {} | {} | {} |",
            cell(&mut lp, &b, hover_n),
            cell(&mut anchored, &b, hover_n),
            cell(&mut pinv, &b, hover_n),
            cell(&mut px4, &b, hover_n)
        );
    }
}
