//! Prints the attainable-moment table of docs/allocation.md for a vehicle file: nominal and
//! after each single failure, what the bridge's allocation (eq. 32–33 with the minimum-norm,
//! lowest-priority yaw column) reaches at the vehicle's weight, with every motor in [0,1].
//! Yaw is given per sign, because after a failure of a hexa-X it is one-sided.
//! Run: `cargo run --release --example frame_yaw_table -- params/hexa-x.toml`.

use nfft::allocate::reference_frames::with_effectiveness;
use nfft::allocate::{
    attainable, Allocator, AllocatorSettings, CheckSettings, Decision, MaxAuthority,
    MinimumNormYaw, ProgramSettings,
};
use nfft::model::Vehicle;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "params/hexa-x.toml".into());
    let v = Vehicle::load(&path)?;
    let b0 = v.b0();
    let m = v.motor_count();
    let weight_n = v.mass_kg() * 9.80665;
    let program = MaxAuthority::new(
        &b0,
        ProgramSettings {
            hover_throttle: v.hover_thrust_fraction(),
            ..Default::default()
        },
    )?;
    let a0 = program.nominal().clone();
    let mut al = Allocator::new(
        MinimumNormYaw::new(program),
        Some(a0),
        AllocatorSettings::default(),
    );
    println!("{path}: {m} motors, weight {weight_n:.1} N");
    println!("| failed motor | roll N·m | pitch N·m | yaw + N·m | yaw − N·m | rotor at zero thrust in hover | yaw |");
    println!("|---|---|---|---|---|---|---|");
    for failed in std::iter::once(None).chain((0..m).map(Some)) {
        let mut eta = vec![1.0; m];
        if let Some(k) = failed {
            eta[k] = 0.0;
        }
        let b = with_effectiveness(&b0, &eta);
        let name = failed.map_or("none".to_string(), |k| (k + 1).to_string());
        let d = al.step(&b);
        if let Decision::KeptLastGood(r) | Decision::NoAllocation(r) = d {
            println!("| {name} | refused: {r} | | | | | |");
            continue;
        }
        let c = al.current().ok_or("no allocation")?;
        let reach = attainable(&c.a, weight_n, CheckSettings::default().bound_tolerance);
        let pinned: Vec<String> = (0..m)
            .filter(|&i| Some(i) != failed && c.a[(i, 0)] * weight_n < 1e-6)
            .map(|i| (i + 1).to_string())
            .collect();
        let yaw = match (d, c.envelope.yaw_one_sided_nm) {
            (Decision::Applied, _) => "two-sided",
            (_, Some(_)) => "one-sided, lowest priority",
            _ => "none",
        };
        println!(
            "| {name} | {:.2} | {:.2} | {:.3} | {:.3} | {} | {yaw} |",
            reach.symmetric_nm(nfft::allocate::Axis::Roll),
            reach.symmetric_nm(nfft::allocate::Axis::Pitch),
            reach.positive_nm[2],
            reach.negative_nm[2],
            if pinned.is_empty() {
                "—".to_string()
            } else {
                pinned.join(", ")
            },
        );
    }
    Ok(())
}
