//! The allocation stage on params/octocopter.toml: η̂ in, factor table out.

use nfft::allocate::{AllocationStage, Decision, Rejection, StageSettings};
use nfft::allocate::{Anchor, ProgramSettings};
use nfft::model::Vehicle;

fn stage(persistent_excitation: bool) -> (Vehicle, AllocationStage) {
    let v = Vehicle::load("params/octocopter.toml").unwrap();
    let settings = StageSettings {
        program: ProgramSettings {
            hover_throttle: v.hover_thrust_fraction(),
            anchor: Anchor::HoverThrust,
            ..ProgramSettings::default()
        },
        persistent_excitation,
        ..StageSettings::default()
    };
    let s = AllocationStage::new(&v.b0(), &v.nominal_factors(), settings).unwrap();
    (v, s)
}

/// (B·F)_cc over the motors, for the true effectiveness `eta`.
fn gain(v: &Vehicle, eta: &[f64], t: &nfft::model::FactorTable, c: usize) -> f64 {
    let b = v.b0();
    t.rows()
        .iter()
        .enumerate()
        .map(|(i, r)| b[(c, i)] * eta[i] * f64::from([r.throttle, r.roll, r.pitch, r.yaw][c]))
        .sum()
}

#[test]
fn motor_6_failure_gives_a_table_with_the_stock_gains() {
    let (v, mut s) = stage(true);
    let before = s.step(&[1.0; 8]);
    assert_eq!(before.decision, Decision::Applied);
    assert_eq!(before.failed_mask, 0);
    let mut eta = [1.0; 8];
    eta[5] = 0.0; // motor 6, the rear-left outboard rotor the paper fails
    let out = s.step(&eta);
    assert_eq!(out.decision, Decision::Applied);
    assert_eq!(out.failed_mask, 1 << 5);
    // Persistent excitation: motor 6 keeps its stock row.
    assert_eq!(out.table.rows()[5], v.nominal_factors().rows()[5]);
    for c in 0..4 {
        let k = s.gains().per_unit[c];
        let g = gain(&v, &eta, &out.table, c);
        assert!((g - k).abs() < 1e-5 * k, "axis {c}: {g} vs stock {k}");
    }
}

#[test]
fn bad_effectiveness_keeps_the_table_in_force() {
    let (v, mut s) = stage(false);
    // Before any allocation: the stock table, and no allocation to fall back on.
    let out = s.step(&[1.0, f64::NAN, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
    assert!(matches!(
        out.decision,
        Decision::NoAllocation(Rejection::NonFiniteInput { motor: 1, .. })
    ));
    assert_eq!(out.table, v.nominal_factors());
    let mut eta = [1.0; 8];
    eta[2] = 0.0;
    let good = s.step(&eta);
    assert_eq!(good.decision, Decision::Applied);
    let out = s.step(&[1.0; 5]);
    assert!(matches!(
        out.decision,
        Decision::KeptLastGood(Rejection::WrongMotorCount {
            expected: 8,
            got: 5
        })
    ));
    assert_eq!(out.table, good.table);
    let out = s.step(&[0.0; 8]);
    assert!(matches!(
        out.decision,
        Decision::KeptLastGood(Rejection::Uncontrollable { .. })
    ));
    assert_eq!(out.table, good.table);
}

/// The stage is owned by one tokio task; it has to move there.
#[test]
fn the_stage_can_move_to_another_thread() {
    fn assert_send<T: Send>() {}
    assert_send::<AllocationStage>();
    let (_, mut s) = stage(true);
    let handle = std::thread::spawn(move || s.step(&[1.0; 8]).decision);
    assert_eq!(handle.join().unwrap(), Decision::Applied);
}
