//! The minimum-norm yaw column on top of eq. 32–33: every single failure of the octocopter is
//! still a checked allocation with B·A = I, and its yaw column is the minimum-norm one.

use nfft::allocate::{
    Allocator, AllocatorSettings, Axis, Decision, MaxAuthority, MinimumNormYaw, ProgramSettings,
};
use nfft::model::Vehicle;

#[test]
fn every_single_failure_keeps_a_checked_allocation_with_minimum_norm_yaw() {
    let v = Vehicle::load("params/octocopter.toml").unwrap();
    let b0 = v.b0();
    for failed in 0..8 {
        let p = MaxAuthority::new(
            &b0,
            ProgramSettings {
                hover_throttle: v.hover_thrust_fraction(),
                ..Default::default()
            },
        )
        .unwrap();
        let a0 = p.nominal().clone();
        let mut al = Allocator::new(
            MinimumNormYaw::new(p),
            Some(a0),
            AllocatorSettings::default(),
        );
        let mut b = b0.clone();
        b.column_mut(failed).fill(0.0);
        let d = al.step(&b);
        assert_eq!(d, Decision::Applied, "motor {}", failed + 1);
        let a = &al.current().unwrap().a;
        let err = (&b * a - nalgebra::Matrix4::identity()).abs().max();
        assert!(err < 1e-9, "motor {}: |B·A − I| = {err}", failed + 1);
        // Minimum norm: the yaw column lies in the row space of B (a = Bᵀ·w for some w).
        let bbt = &b * b.transpose();
        let w = bbt.try_inverse().unwrap() * (&b * a.column(3));
        let in_row_space = b.transpose() * w;
        assert!(
            (in_row_space - a.column(3)).abs().max() < 1e-9,
            "motor {}",
            failed + 1
        );
        assert_eq!(a[(failed, 3)], 0.0, "the dead motor gets no yaw");
    }
}

fn allocator_for(v: &Vehicle) -> Allocator<MinimumNormYaw<MaxAuthority>> {
    let p = MaxAuthority::new(
        &v.b0(),
        ProgramSettings {
            hover_throttle: v.hover_thrust_fraction(),
            ..Default::default()
        },
    )
    .unwrap();
    let a0 = p.nominal().clone();
    Allocator::new(
        MinimumNormYaw::new(p),
        Some(a0),
        AllocatorSettings::default(),
    )
}

/// A hexa-X (PNPNPN) with one rotor out: holding zero yaw moment at hover pins the opposite
/// rotor at zero thrust, so yaw is left in one direction only. Thrust, roll and pitch stay
/// exact; yaw gets a lowest-priority column that moves yaw alone, and the envelope says which
/// way it reaches.
#[test]
fn hexa_single_failures_keep_a_one_sided_yaw_column_at_the_lowest_priority() {
    let v = Vehicle::load("params/hexa-x.toml").unwrap();
    let b0 = v.b0();
    let weight_n = v.mass_kg() * 9.80665;
    for failed in 0..6 {
        let mut al = allocator_for(&v);
        let mut b = b0.clone();
        b.column_mut(failed).fill(0.0);
        let d = al.step(&b);
        assert_eq!(d, Decision::DroppedAxis(Axis::Yaw), "motor {}", failed + 1);
        let c = al.current().unwrap();
        let ba = &b * &c.a;
        for r in 0..4 {
            for col in 0..3 {
                if r < 3 {
                    let want = if r == col { 1.0 } else { 0.0 };
                    assert!(
                        (ba[(r, col)] - want).abs() < 1e-9,
                        "motor {}: {ba}",
                        failed + 1
                    );
                }
            }
            // The yaw column moves yaw and nothing else.
            let want = if r == 3 { 1.0 } else { 0.0 };
            assert!(
                (ba[(r, 3)] - want).abs() < 1e-9,
                "motor {}: {ba}",
                failed + 1
            );
        }
        let [pos, neg] = c.envelope.yaw_one_sided_nm.expect("one-sided yaw recorded");
        let (big, small) = (pos.max(neg), pos.min(neg));
        assert!(
            small < 1e-6 && big > 0.05,
            "motor {}: {pos} / {neg}",
            failed + 1
        );
        // The rotor opposite the failed one is the one pinned at zero: the yaw it has left is
        // the sign of its reaction torque, and that is the sign the envelope gives.
        let reach = nfft::allocate::attainable(&c.a, weight_n, 1e-9);
        assert!(
            (reach.positive_nm[2] > reach.negative_nm[2]) == (pos > neg),
            "motor {}",
            failed + 1
        );
        assert_eq!(c.envelope.torque_nm[2], 0.0, "no two-sided yaw is promised");
    }
}

/// A quad-X on three rotors spans only three axes: no yaw column is invented for it, and the
/// step is still refused (no static hover with two-sided roll and pitch).
#[test]
fn quad_single_failures_get_no_yaw_column() {
    let v = Vehicle::load("params/quad-x.toml").unwrap();
    for failed in 0..4 {
        let mut al = allocator_for(&v);
        let mut b = v.b0();
        b.column_mut(failed).fill(0.0);
        let d = al.step(&b);
        assert!(
            matches!(d, Decision::NoAllocation(_)),
            "motor {}: {d:?}",
            failed + 1
        );
    }
}

/// The checks hold a lowest-priority yaw column to what the others are held to: a column that
/// also moves roll, or one that leaves [0,1] at its one-sided vertex, is refused.
#[test]
fn a_lowest_priority_yaw_column_is_checked_like_a_kept_one() {
    use nfft::allocate::checks::{check, CheckFailure, CheckSettings};
    use nfft::allocate::{Method, Solved};
    let v = Vehicle::load("params/hexa-x.toml").unwrap();
    let mut b = v.b0();
    b.column_mut(0).fill(0.0);
    let mut method = allocator_for(&v);
    let mut a = nfft::allocate::AllocationMatrix::zeros(6);
    let solved: Solved = method.method_mut().solve(&b, &mut a).unwrap();
    let settings = CheckSettings::default();
    check(&b, &a, &solved, None, &settings).expect("as solved, it passes");

    let mut rolls = a.clone();
    for i in 0..6 {
        rolls[(i, 3)] += 1e-3 * a[(i, 1)];
    }
    assert!(matches!(
        check(&b, &rolls, &solved, None, &settings),
        Err(CheckFailure::Residual { .. })
    ));

    let mut too_far = solved;
    too_far.envelope.yaw_one_sided_nm = Some([10.0, 0.0]);
    assert!(matches!(
        check(&b, &a, &too_far, None, &settings),
        Err(CheckFailure::Bounds {
            axis: Axis::Yaw,
            ..
        })
    ));

    let mut no_record = solved;
    no_record.envelope.yaw_one_sided_nm = None;
    assert!(matches!(
        check(&b, &a, &no_record, None, &settings),
        Err(CheckFailure::DroppedAxisNotZero { axis: Axis::Yaw })
    ));
}
