//! The factor table against a mixer that follows AP_MotorsMatrix::output_armed_stabilizing
//! (libraries/AP_Motors/AP_MotorsMatrix.cpp, as read for this project): yaw limited to the
//! headroom left by roll and pitch, roll+pitch+yaw scaled together when they do not fit, the
//! throttle moved to the best place, then every output clamped to [0,1]. When src/sim lands,
//! the same assertions should run against its mixer.

use nfft::allocate::factors::{keep_failed_rows_nominal, normalised_table, table_for};
use nfft::allocate::reference_frames::{paper_octocopter, quad_x, with_effectiveness};
use nfft::allocate::{
    ActuationMatrix, AllocationMatrix, Allocator, AllocatorSettings, AxisGains, MaxAuthority,
    ProgramSettings,
};
use nfft::model::{FactorTable, MotorFactors};

/// The mixer, f32 like the flight controller. Inputs: throttle 0..1, roll/pitch/yaw ±1.
fn mix(table: &FactorTable, throttle: f32, roll: f32, pitch: f32, yaw: f32) -> Vec<f32> {
    let rows = table.rows();
    let throttle_avg_max = throttle;
    let mut rp: Vec<f32> = rows
        .iter()
        .map(|f| roll * f.roll + pitch * f.pitch)
        .collect();
    // Yaw gets what roll and pitch leave, at the throttle that best centres the outputs.
    let best = throttle_avg_max.min(0.5);
    let mut yaw_allowed = 1.0f32;
    for (f, rp_i) in rows.iter().zip(&rp) {
        if f.yaw != 0.0 {
            let at_best = best * f.throttle + rp_i;
            let room = if yaw * f.yaw > 0.0 {
                1.0 - at_best
            } else {
                at_best
            };
            yaw_allowed = yaw_allowed.min(room.max(0.0) / f.yaw.abs());
        }
    }
    let yaw = yaw.clamp(-yaw_allowed, yaw_allowed);
    let (mut low, mut high) = (1.0f32, -1.0f32);
    for (f, rp_i) in rows.iter().zip(rp.iter_mut()) {
        *rp_i += yaw * f.yaw;
        low = low.min(*rp_i);
        high = high.max(*rp_i);
    }
    let mut scale = 1.0f32;
    if high - low > 1.0 {
        scale = 1.0 / (high - low);
    }
    if throttle_avg_max + low < 0.0 {
        scale = scale.min(-throttle_avg_max / low);
    }
    low *= scale;
    high *= scale;
    let best = -low;
    let mut adj = throttle - best;
    if scale < 1.0 {
        adj = 0.0;
    } else if adj < 0.0 {
        adj = 0.0;
    } else if adj > 1.0 - (best + high) {
        adj = 1.0 - (best + high);
    }
    let t = best + adj;
    rows.iter()
        .zip(&rp)
        .map(|(f, rp_i)| (t * f.throttle + scale * rp_i).clamp(0.0, 1.0))
        .collect()
}

fn wrench(b: &ActuationMatrix, u: &[f32]) -> [f64; 4] {
    let mut w = [0.0; 4];
    for (r, w) in w.iter_mut().enumerate() {
        *w = u
            .iter()
            .enumerate()
            .map(|(i, u)| b[(r, i)] * f64::from(*u))
            .sum();
    }
    w
}

fn program(b0: &ActuationMatrix, h: f64) -> Allocator<MaxAuthority> {
    let p = MaxAuthority::new(
        b0,
        ProgramSettings {
            hover_throttle: h,
            ..ProgramSettings::default()
        },
    )
    .unwrap();
    let nominal = p.nominal().clone();
    Allocator::new(p, Some(nominal), AllocatorSettings::default())
}

#[test]
fn nominal_quad_x_table_is_arducopters_stock_table() {
    let b0 = quad_x();
    let lp = program(&b0, 0.5);
    let table = normalised_table(lp.method().nominal()).unwrap();
    // AP_MotorsMatrix::setup_motors quad-X after normalise_rpy_factors, by hand:
    // roll = 0.5·cos(θ+90°)/0.707, pitch = 0.5·cos θ/0.707, yaw = ±0.5, throttle = 1.
    let stock = [
        (-0.5, 0.5, 0.5),
        (0.5, -0.5, 0.5),
        (0.5, 0.5, -0.5),
        (-0.5, -0.5, -0.5),
    ];
    for (row, (r, p, y)) in table.rows().iter().zip(stock) {
        assert!(
            (row.roll - r).abs() < 1e-5
                && (row.pitch - p).abs() < 1e-5
                && (row.yaw - y).abs() < 1e-5,
            "{row:?}"
        );
        assert!((row.throttle - 1.0).abs() < 1e-5);
    }
    // Hand-computed mix: throttle 0.5 with roll 0.2 moves each motor by 0.2·0.5.
    let u = mix(&table, 0.5, 0.2, 0.0, 0.0);
    for (u, expected) in u.iter().zip([0.4, 0.6, 0.6, 0.4]) {
        assert!((u - expected).abs() < 1e-6, "{u} vs {expected}");
    }
    // Hand-computed saturation: roll 1 and pitch 1 want motor 2 at 0.5+1 and motor 1 at 0.5−0+… :
    // rpy outputs are [0, 1, 0, -1]·… → spread 2 > 1, so everything is scaled by 1/2.
    let u = mix(&table, 0.5, 1.0, 1.0, 0.0);
    for (u, expected) in u.iter().zip([0.5, 0.5, 1.0, 0.0]) {
        assert!((u - expected).abs() < 1e-6, "{u} vs {expected}");
    }
}

#[test]
fn nominal_octocopter_table_follows_normalise_rpy_factors() {
    let b0 = paper_octocopter();
    let lp = program(&b0, 0.384);
    let table = normalised_table(lp.method().nominal()).unwrap();
    for row in table.rows() {
        assert!(
            row.roll.abs() <= 0.5 + 1e-6
                && row.pitch.abs() <= 0.5 + 1e-6
                && row.yaw.abs() <= 0.5 + 1e-6
        );
        assert!(row.throttle >= 0.0 && row.throttle <= 1.0 + 1e-6);
    }
    let peak = |f: fn(&MotorFactors) -> f32| {
        table
            .rows()
            .iter()
            .map(|r| f(r).abs())
            .fold(0.0f32, f32::max)
    };
    assert!(
        (peak(|r| r.roll) - 0.5).abs() < 1e-6
            && (peak(|r| r.pitch) - 0.5).abs() < 1e-6
            && (peak(|r| r.yaw) - 0.5).abs() < 1e-6
    );
}

/// Each axis keeps its nominal gain after every single failure: the mixer's wrench for the
/// same (unsaturated) commands is the nominal one.
#[test]
fn post_failure_tables_keep_each_axis_gain_through_the_mixer() {
    let b0 = paper_octocopter();
    let mut lp = program(&b0, 0.384);
    let nominal_table = normalised_table(lp.method().nominal()).unwrap();
    let gains = AxisGains::of(&b0, &nominal_table).unwrap();
    assert!(
        gains.nominal_coupling < 1e-6,
        "symmetric frame: {}",
        gains.nominal_coupling
    );
    let commands = [
        (0.40f32, 0.05f32, -0.03f32, 0.02f32),
        (0.45, -0.04, 0.06, -0.03),
        (0.35, 0.0, 0.0, 0.05),
    ];
    for failed in 0..8 {
        let mut eta = [1.0; 8];
        eta[failed] = 0.0;
        let b = with_effectiveness(&b0, &eta);
        assert!(lp.step(&b).is_new());
        let a: AllocationMatrix = lp.current().unwrap().a.clone();
        let table = table_for(&a, &gains).unwrap();
        let mut worst_factor = 0.0f32;
        for row in table.rows() {
            worst_factor = worst_factor
                .max(row.roll.abs())
                .max(row.pitch.abs())
                .max(row.yaw.abs());
        }
        for (t, r, p, y) in commands {
            let nominal = wrench(&b0, &mix(&nominal_table, t, r, p, y));
            let after = wrench(&b, &mix(&table, t, r, p, y));
            let wanted = [
                gains.per_unit[0] * f64::from(t),
                gains.per_unit[1] * f64::from(r),
                gains.per_unit[2] * f64::from(p),
                gains.per_unit[3] * f64::from(y),
            ];
            for c in 0..4 {
                let tol = 1e-4 * gains.per_unit[c];
                assert!(
                    (nominal[c] - wanted[c]).abs() < tol,
                    "nominal axis {c}: {} vs {}",
                    nominal[c],
                    wanted[c]
                );
                assert!(
                    (after[c] - wanted[c]).abs() < tol,
                    "motor {} out, axis {c}: {} vs {}",
                    failed + 1,
                    after[c],
                    wanted[c]
                );
            }
        }
        println!(
            "motor {} out: largest |roll|,|pitch|,|yaw| factor {worst_factor:.3}",
            failed + 1
        );
    }
}

#[test]
fn failed_rows_can_be_kept_nominal_for_persistent_excitation() {
    let b0 = paper_octocopter();
    let mut lp = program(&b0, 0.384);
    let nominal_table = normalised_table(lp.method().nominal()).unwrap();
    let gains = AxisGains::of(&b0, &nominal_table).unwrap();
    let mut eta = [1.0; 8];
    eta[4] = 0.0; // motor 5
    let b = with_effectiveness(&b0, &eta);
    assert!(lp.step(&b).is_new());
    let mut table = table_for(&lp.current().unwrap().a, &gains).unwrap();
    keep_failed_rows_nominal(&mut table, &nominal_table, 1 << 4).unwrap();
    assert_eq!(table.rows()[4], nominal_table.rows()[4]);
    // The dead motor's row changes nothing the vehicle feels.
    let after = wrench(&b, &mix(&table, 0.4, 0.05, -0.03, 0.02));
    let wanted = [
        gains.per_unit[0] * 0.4,
        gains.per_unit[1] * 0.05,
        gains.per_unit[2] * -0.03,
        gains.per_unit[3] * 0.02,
    ];
    for c in 0..4 {
        assert!(
            (after[c] - wanted[c]).abs() < 1e-3 * gains.per_unit[c],
            "axis {c}: {} vs {}",
            after[c],
            wanted[c]
        );
    }
}

#[test]
fn non_finite_allocations_never_become_tables() {
    let mut a = AllocationMatrix::zeros(4);
    a[(2, 1)] = f64::NAN;
    let gains = AxisGains {
        per_unit: [1.0; 4],
        nominal_coupling: 0.0,
    };
    assert!(table_for(&a, &gains).is_err());
    assert!(normalised_table(&a).is_err());
    let huge = AllocationMatrix::from_element(4, 1e300);
    assert!(table_for(&huge, &gains).is_err());
    assert!(table_for(&AllocationMatrix::zeros(13), &gains).is_err());
}
