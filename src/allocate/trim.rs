//! A moment trim carried by the thrust column: Ā_T' = Ā_T − Σ_k (d_k / T_ref)·Ā_k over
//! k ∈ {roll, pitch, yaw}, so that B·Ā_T' = [1, −d/T_ref]: at the reference thrust the throttle
//! alone cancels a steady disturbance moment d, and B·Ā stays I on the torque columns.
//!
//! Why: once a failure-aware table decouples the axes (B·A = I), a steady moment the fault
//! model leaves over (in forward flight, the rotor drag of a vehicle with one side short of a
//! rotor yaws it) has to be held by the attitude integrators alone. ArduCopter's yaw rate
//! loop integrates slowly (ATC_RAT_YAW_I is a tenth of its P) and its mixer clips yaw first,
//! so with the decoupled table the octocopter's yaw ran 12–29° off in the paper's scenario
//! against 6–9° with the nominal mixer, whose dead-motor cross-coupling happened to lend the
//! roll and pitch integrators to yaw. ArduPilot's scripting API has no torque offset; the
//! throttle column is where a mixer can carry one. docs/allocation.md, "Moment trim".

use nalgebra::Vector3;

use super::envelope::{attainable, Envelope};
use super::AllocationMatrix;

/// How far a trim may go.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrimLimits {
    /// Largest trim per axis, N·m (from the healthy vehicle's attainable moments).
    pub max_nm: [f64; 3],
    /// At the reference thrust the trimmed table must still reach this fraction of the
    /// untrimmed table's moment, in both signs, on every axis it keeps.
    pub min_room_fraction: f64,
}

/// The trim actually carried by `out`: `d` bounded by `limits.max_nm`, then halved (up to four
/// times) until every motor stays in [0, 1] at `thrust_ref_n` and the room rule holds.
/// `None` (and `out` unspecified) when no trim fits, or on a bad reference thrust.
pub fn fit_trim(
    a: &AllocationMatrix,
    envelope: &Envelope,
    d: &Vector3<f64>,
    thrust_ref_n: f64,
    limits: &TrimLimits,
    out: &mut AllocationMatrix,
) -> Option<Vector3<f64>> {
    let mut d = bounded_moment(d, &limits.max_nm);
    // A lowest-priority yaw column reaches one way only: the trim commands −d, so only the
    // part of the yaw disturbance that side can answer is trimmed (else no trim at all fits).
    if let Some([pos, neg]) = envelope.yaw_one_sided_nm {
        d[2] = d[2].clamp(-pos, neg);
    }
    for _ in 0..5 {
        if !trim_thrust_column(a, &d, thrust_ref_n, out) {
            return None;
        }
        let reach = attainable(out, thrust_ref_n, 1e-9);
        let roomy = reach.thrust_feasible
            && (0..3).all(|k| {
                let need = envelope.torque_nm[k] * limits.min_room_fraction;
                reach.positive_nm[k] >= need && reach.negative_nm[k] >= need
            });
        if roomy {
            return Some(-d);
        }
        d *= 0.5;
    }
    None
}

/// `d` with each axis bounded to ±`max_nm` on that axis and non-finite axes zeroed.
pub fn bounded_moment(d: &Vector3<f64>, max_nm: &[f64; 3]) -> Vector3<f64> {
    let mut out = Vector3::zeros();
    for k in 0..3 {
        let lim = max_nm[k].max(0.0);
        if d[k].is_finite() && lim.is_finite() {
            out[k] = d[k].clamp(-lim, lim);
        }
    }
    out
}

/// Writes `a` with its thrust column trimmed to cancel `moment_nm` at `thrust_ref_n` into
/// `out` (same shape). Returns false, leaving `out` untouched, on a non-positive or
/// non-finite reference thrust or a shape mismatch.
pub fn trim_thrust_column(
    a: &AllocationMatrix,
    moment_nm: &Vector3<f64>,
    thrust_ref_n: f64,
    out: &mut AllocationMatrix,
) -> bool {
    if !(thrust_ref_n.is_finite() && thrust_ref_n > 0.0) || out.nrows() != a.nrows() {
        return false;
    }
    out.copy_from(a);
    for i in 0..a.nrows() {
        let mut t = a[(i, 0)];
        for k in 0..3 {
            t -= moment_nm[k] / thrust_ref_n * a[(i, k + 1)];
        }
        out[(i, 0)] = t;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Vehicle;

    #[test]
    fn trimmed_thrust_column_makes_the_opposite_moment_and_leaves_the_rest() {
        let v = Vehicle::load("params/octocopter.toml").unwrap();
        let b0 = v.b0();
        let mut a = AllocationMatrix::zeros(b0.ncols());
        crate::allocate::baselines::right_pseudo_inverse(&b0, None, &mut a).unwrap();
        let d = Vector3::new(0.3, -0.2, 0.5);
        let mut out = a.clone();
        assert!(trim_thrust_column(&a, &d, 90.0, &mut out));
        let ba = &b0 * &out;
        assert!((ba[(0, 0)] - 1.0).abs() < 1e-9);
        for k in 0..3 {
            assert!((ba[(k + 1, 0)] + d[k] / 90.0).abs() < 1e-9, "{ba}");
            for c in 1..4 {
                let want = if c == k + 1 { 1.0 } else { 0.0 };
                assert!((ba[(k + 1, c)] - want).abs() < 1e-9);
            }
        }
        assert!(!trim_thrust_column(&a, &d, f64::NAN, &mut out));
    }

    #[test]
    fn bounds_cap_each_axis_and_drop_non_finite_ones() {
        let b = bounded_moment(&Vector3::new(5.0, f64::NAN, 1.0), &[1.0, 1.0, 0.0]);
        assert_eq!(b, Vector3::new(1.0, 0.0, 0.0));
    }

    #[test]
    fn a_fitted_trim_keeps_every_motor_in_range_and_room_on_every_axis() {
        use crate::allocate::reference_frames::with_effectiveness;
        use crate::allocate::{Allocator, AllocatorSettings, MaxAuthority, ProgramSettings};
        let v = Vehicle::load("params/octocopter.toml").unwrap();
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
        let mut alloc = Allocator::new(program, Some(nominal), AllocatorSettings::default());
        let mut eta = [1.0; 8];
        eta[5] = 0.0;
        alloc.step(&with_effectiveness(&b0, &eta));
        let current = alloc.current().unwrap();
        let thrust = v.mass_kg() * crate::model::vehicle::GRAVITY_MSS;
        let limits = TrimLimits {
            max_nm: [5.0, 5.0, 5.0],
            min_room_fraction: 0.25,
        };
        let mut out = current.a.clone();
        // No disturbance, no trim.
        let none = fit_trim(
            &current.a,
            &current.envelope,
            &Vector3::zeros(),
            thrust,
            &limits,
            &mut out,
        );
        assert_eq!(none, Some(Vector3::zeros()));
        // A yaw disturbance far beyond the motors' reach is halved until it fits.
        let big = Vector3::new(0.0, 0.0, 50.0);
        let made = fit_trim(
            &current.a,
            &current.envelope,
            &big,
            thrust,
            &limits,
            &mut out,
        )
        .unwrap();
        assert!(made.z < 0.0 && made.z > -50.0, "{made}");
        let reach = attainable(&out, thrust, 1e-9);
        assert!(reach.thrust_feasible);
        for k in 0..3 {
            let need = current.envelope.torque_nm[k] * 0.25;
            assert!(
                reach.positive_nm[k] >= need && reach.negative_nm[k] >= need,
                "{reach:?}"
            );
        }
        // The thrust column makes exactly the trim at the reference thrust.
        let ba = &with_effectiveness(&b0, &eta) * &out;
        assert!((ba[(3, 0)] * thrust - made.z).abs() < 1e-9);
    }

    /// A hexa-X with motor 1 out keeps yaw one way (positive here): a yaw disturbance that
    /// side can answer is trimmed, the other is left to the FC, and the roll trim fits either way.
    #[test]
    fn a_one_sided_yaw_is_trimmed_only_towards_the_side_it_has() {
        use crate::allocate::reference_frames::with_effectiveness;
        use crate::allocate::{Method, MinimumNormYaw, ProgramSettings};
        let v = Vehicle::load("params/hexa-x.toml").unwrap();
        let b0 = v.b0();
        let mut eta = [1.0; 6];
        eta[0] = 0.0;
        let b = with_effectiveness(&b0, &eta);
        let settings = ProgramSettings {
            hover_throttle: v.hover_thrust_fraction(),
            ..ProgramSettings::default()
        };
        let mut method =
            MinimumNormYaw::new(super::super::MaxAuthority::new(&b0, settings).unwrap());
        let mut a = AllocationMatrix::zeros(6);
        let solved = method.solve(&b, &mut a).unwrap();
        let [pos, neg] = solved.envelope.yaw_one_sided_nm.unwrap();
        assert!(pos > 0.1 && neg < 1e-6, "{pos} / {neg}");
        let thrust = v.mass_kg() * 9.80665;
        let limits = TrimLimits {
            max_nm: [1.0; 3],
            min_room_fraction: 0.25,
        };
        let mut out = a.clone();
        // The trim commands −d: a disturbance of −0.05 N·m needs +0.05, which exists.
        let made = fit_trim(
            &a,
            &solved.envelope,
            &Vector3::new(0.2, 0.0, -0.05),
            thrust,
            &limits,
            &mut out,
        )
        .expect("a trim fits");
        assert!(
            (made.z - 0.05).abs() < 1e-9 && (made.x + 0.2).abs() < 1e-9,
            "{made}"
        );
        let made = fit_trim(
            &a,
            &solved.envelope,
            &Vector3::new(0.2, 0.0, 0.05),
            thrust,
            &limits,
            &mut out,
        )
        .expect("the roll trim still fits");
        assert!(made.z.abs() < 1e-6 && (made.x + 0.2).abs() < 1e-9, "{made}");
    }
}
