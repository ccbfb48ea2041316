//! The allocator on the vehicles of params/, through `model::Vehicle` (B0 and the stock
//! nominal factor table), rather than on the reference geometries.

use nfft::allocate::factors::table_for;
use nfft::allocate::reference_frames::{paper_octocopter, with_effectiveness};
use nfft::allocate::{
    Allocator, AllocatorSettings, Axis, AxisGains, Decision, MaxAuthority, ProgramSettings,
    Rejection,
};
use nfft::model::Vehicle;

fn allocator(v: &Vehicle) -> Allocator<MaxAuthority> {
    let b0 = v.b0();
    let program = MaxAuthority::new(
        &b0,
        ProgramSettings {
            hover_throttle: v.hover_thrust_fraction(),
            ..ProgramSettings::default()
        },
    )
    .unwrap();
    let nominal = program.nominal().clone();
    Allocator::new(program, Some(nominal), AllocatorSettings::default())
}

#[test]
fn the_octocopter_file_is_the_reference_geometry() {
    let v = Vehicle::load("params/octocopter.toml").unwrap();
    let d = (v.b0() - paper_octocopter()).abs().max();
    assert!(
        d < 1e-9,
        "params/octocopter.toml B0 differs from the reference by {d:e}"
    );
}

#[test]
fn vehicle_files_single_failures() {
    for (file, expect_yaw) in [
        ("params/octocopter.toml", true),
        ("params/quad-x.toml", false),
        ("params/hexa-x.toml", false),
    ] {
        let v = Vehicle::load(file).unwrap();
        let b0 = v.b0();
        let m = b0.ncols();
        let mut alloc = allocator(&v);
        assert_eq!(alloc.step(&b0), Decision::Applied, "{file} nominal");
        // Per-axis gains of the stock table the flight controller is tuned for.
        let gains = AxisGains::of(&b0, &v.nominal_factors()).unwrap();
        for f in 0..m {
            let mut eta = vec![1.0; m];
            eta[f] = 0.0;
            let b = with_effectiveness(&b0, &eta);
            let d = alloc.step(&b);
            println!("{file} motor {} out: {d:?}", f + 1);
            if expect_yaw {
                assert_eq!(d, Decision::Applied, "{file} motor {}", f + 1);
            } else {
                match d {
                    Decision::DroppedAxis(Axis::Yaw) => {}
                    Decision::KeptLastGood(Rejection::Uncontrollable {
                        yaw_given_up: true,
                        ..
                    }) => continue,
                    other => panic!("{file} motor {}: {other:?}", f + 1),
                }
            }
            let cur = alloc.current().unwrap();
            // B·F keeps the stock table's gain on every kept axis.
            let table = table_for(&cur.a, &gains).unwrap();
            for c in 0..4 {
                if cur.dropped.map(Axis::index) == Some(c) {
                    continue;
                }
                let gain: f64 = table
                    .rows()
                    .iter()
                    .enumerate()
                    .map(|(i, r)| {
                        let fac = [r.throttle, r.roll, r.pitch, r.yaw][c];
                        b[(c, i)] * f64::from(fac)
                    })
                    .sum();
                let rel = (gain - gains.per_unit[c]).abs() / gains.per_unit[c];
                assert!(
                    rel < 1e-5,
                    "{file} motor {} axis {c}: gain off by {rel:e}",
                    f + 1
                );
            }
        }
    }
}
