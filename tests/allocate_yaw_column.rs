//! The minimum-norm yaw column on top of eq. 32–33: every single failure of the octocopter is
//! still a checked allocation with B·A = I, and its yaw column is the minimum-norm one.

use nfft::allocate::{
    Allocator, AllocatorSettings, Decision, MaxAuthority, MinimumNormYaw, ProgramSettings,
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
