//! What the simulator's ArduCopter mixer (src/sim/fc/mixer.rs) delivers, for the octocopter at
//! hover throttle, per unit of the stock gain on each axis: the stock table on the healthy
//! vehicle, the stock table after motor 6 dies, and the allocator's table after motor 6 dies.
//! Run: `cargo run --release --example allocation_saturation` (docs/allocation.md).

use nfft::allocate::factors::table_for;
use nfft::allocate::reference_frames::with_effectiveness;
use nfft::allocate::{Allocator, AllocatorSettings, AxisGains, MaxAuthority, ProgramSettings};
use nfft::model::Vehicle;
use nfft::sim::fc::mixer::{Mixer, MixerInput};
fn main() {
    let v = Vehicle::load("params/octocopter.toml").unwrap();
    let b0 = v.b0();
    let stock = v.nominal_factors();
    let gains = AxisGains::of(&b0, &stock).unwrap();
    let p = MaxAuthority::new(
        &b0,
        ProgramSettings {
            hover_throttle: v.hover_thrust_fraction(),
            ..Default::default()
        },
    )
    .unwrap();
    let n = p.nominal().clone();
    let mut a = Allocator::new(p, Some(n), AllocatorSettings::default());
    let mut eta = [1.0; 8];
    eta[5] = 0.0;
    let b = with_effectiveness(&b0, &eta);
    a.step(&b);
    let t = table_for(&a.current().unwrap().a, &gains).unwrap();
    println!("| table | demand roll / pitch / yaw | thrust | roll | pitch | yaw | mixer limited |");
    println!("|---|---|---|---|---|---|---|");
    for (name, tab, bb) in [
        ("stock nominal", stock, &b0),
        ("stock, motor 6 dead", stock, &b),
        ("nfft, motor 6 dead", t, &b),
    ] {
        for (r, p, y) in [
            (0.2, 0.0, 0.0),
            (0.5, 0.0, 0.0),
            (1.0, 0.0, 0.0),
            (-1.0, 0.0, 0.0),
            (0.0, 0.0, 0.3),
            (0.0, 0.0, -0.3),
            (0.5, 0.5, 0.2),
        ] {
            let mut m = Mixer::new(stock, *v.output_chain(), 0.0025);
            m.load_factors(tab);
            let mut pwm = [0.0; 12];
            m.output(
                &MixerInput {
                    roll: r,
                    pitch: p,
                    yaw: y,
                    throttle: 0.384,
                    throttle_avg_max: 0.384,
                },
                0.5,
                &mut pwm,
            );
            let u = m.thrust_out();
            let w: Vec<f64> = (0..4)
                .map(|c| {
                    u.iter()
                        .enumerate()
                        .map(|(i, u)| bb[(c, i)] * u.clamp(0.0, 1.0))
                        .sum::<f64>()
                        / gains.per_unit[c]
                })
                .collect();
            println!(
                "| {name} | {r:.2} / {p:.2} / {y:.2} | {:.3} | {:.3} | {:.3} | {:.3} | {} |",
                w[0],
                w[1],
                w[2],
                w[3],
                if m.limits.roll || m.limits.yaw {
                    "yes"
                } else {
                    "no"
                }
            );
        }
    }
}
