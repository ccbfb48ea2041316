//! The simulated flight controller's mixer against hand-computed AP_MotorsMatrix cases.
//! Each expected value below is worked out by hand from output_armed_stabilizing's steps
//! (libraries/AP_Motors/AP_MotorsMatrix.cpp) for ArduPilot's QUAD/X factors:
//! motor 1 (45°, CCW): roll −½, pitch +½, yaw +½; motor 2 (−135°, CCW): +½, −½, +½;
//! motor 3 (−45°, CW): +½, +½, −½; motor 4 (135°, CW): −½, −½, −½; throttle 1.

use nfft::model::{FactorTable, MotorFactors, Vehicle};
use nfft::sim::fc::{Mixer, MixerInput};

fn quad() -> (Vehicle, Mixer) {
    let v = Vehicle::load(concat!(env!("CARGO_MANIFEST_DIR"), "/params/quad-x.toml")).unwrap();
    let m = Mixer::new(v.nominal_factors(), *v.output_chain(), 1.0 / 400.0);
    (v, m)
}

fn run(m: &mut Mixer, roll: f64, pitch: f64, yaw: f64, throttle: f64) -> Vec<f64> {
    let mut pwm = vec![0.0; m.motor_count()];
    m.output(
        &MixerInput {
            roll,
            pitch,
            yaw,
            throttle,
            throttle_avg_max: throttle,
        },
        0.5,
        &mut pwm,
    );
    m.thrust_out().to_vec()
}

fn close(a: &[f64], b: &[f64]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() < 1e-6, "got {a:?}, expected {b:?}");
    }
}

#[test]
fn quad_x_factors_are_arducopters() {
    let (v, _) = quad();
    let f = v.nominal_factors();
    let expect = [
        (-0.5, 0.5, 0.5),
        (0.5, -0.5, 0.5),
        (0.5, 0.5, -0.5),
        (-0.5, -0.5, -0.5),
    ];
    for (r, e) in f.rows().iter().zip(expect) {
        assert!(
            (r.roll - e.0).abs() < 1e-6
                && (r.pitch - e.1).abs() < 1e-6
                && (r.yaw - e.2).abs() < 1e-6,
            "{r:?}"
        );
        assert!((r.throttle - 1.0).abs() < 1e-6);
    }
}

#[test]
fn roll_within_range_is_added_about_the_throttle() {
    let (v, mut m) = quad();
    // rp = ∓0.05; best throttle 0.5; rpy_low −0.05 → thr_adj 0.45; outputs 0.5 ± 0.05.
    close(&run(&mut m, 0.1, 0.0, 0.0, 0.5), &[0.45, 0.55, 0.55, 0.45]);
    assert_eq!(m.limits, Default::default());
    // And to PWM through the thrust curve: r = (−0.35 + √(0.35² + 4·0.65·0.45)) / 1.3.
    let mut pwm = vec![0.0; 4];
    m.output(
        &MixerInput {
            roll: 0.1,
            pitch: 0.0,
            yaw: 0.0,
            throttle: 0.5,
            throttle_avg_max: 0.5,
        },
        0.5,
        &mut pwm,
    );
    let r: f64 = (-0.35 + (0.1225f64 + 4.0 * 0.65 * 0.45).sqrt()) / 1.3;
    assert!(
        (pwm[0] - (1000.0 + 1000.0 * (0.15 + 0.8 * r))).abs() < 1e-6,
        "{pwm:?}"
    );
    assert!((pwm[0] - v.output_chain().thrust_fraction_to_pwm(0.45)).abs() < 1e-9);
}

#[test]
fn yaw_is_cut_to_the_room_the_motors_have() {
    let (_, mut m) = quad();
    // rp = (−0.3, 0.3, 0.3, −0.3) about 0.5; yaw > 0: room of motor 2 (1 − 0.8)/0.5 = 0.4 and
    // of motor 4 (0.5 − 0.3)/0.5 = 0.4 → yaw 0.4 (above MOT_YAW_HEADROOM's 0.2), limit.yaw.
    // With yaw: (−0.1, 0.5, 0.1, −0.5); range exactly 1, no scaling; outputs 0.5 + that.
    close(&run(&mut m, 0.6, 0.0, 0.8, 0.5), &[0.4, 1.0, 0.6, 0.0]);
    assert!(m.limits.yaw && !m.limits.roll && !m.limits.pitch);
}

#[test]
fn roll_and_pitch_are_scaled_when_they_do_not_fit() {
    let (_, mut m) = quad();
    // rp = (−0.2, 0.2, 0.8, −0.8): range 1.6 → rpy_scale 1/1.6 = 0.625; best throttle 0.5;
    // thr_adj forced to 0; outputs 0.5 + 0.625·rp.
    close(&run(&mut m, 1.0, 0.6, 0.0, 0.5), &[0.375, 0.625, 1.0, 0.0]);
    assert!(m.limits.roll && m.limits.pitch && m.limits.yaw && !m.limits.throttle_upper);
}

#[test]
fn high_throttle_gives_way_to_attitude() {
    let (_, mut m) = quad();
    // rp ±0.1; best throttle −rpy_low = 0.1; wanted thr_adj 0.85 > 1 − (0.1 + 0.1) → 0.8,
    // limit.throttle_upper; throttle delivered 0.9.
    close(&run(&mut m, 0.2, 0.0, 0.0, 0.95), &[0.8, 1.0, 1.0, 0.8]);
    assert!(m.limits.throttle_upper);
    assert!((m.throttle_out() - 0.9).abs() < 1e-9);
    // Zero and NaN throttle hit the lower limit.
    run(&mut m, 0.0, 0.0, 0.0, f64::NAN);
    assert!(m.limits.throttle_lower);
}

#[test]
fn load_factors_copies_the_table_as_given() {
    let (_, mut m) = quad();
    let rows: Vec<MotorFactors> = m
        .factors()
        .rows()
        .iter()
        .map(|r| MotorFactors {
            roll: r.roll * 2.0,
            ..*r
        })
        .collect();
    assert!(m.load_factors(FactorTable::new(&rows).unwrap()));
    assert_eq!(
        m.factors().rows()[0].roll,
        -1.0,
        "no renormalisation on this path"
    );
    close(&run(&mut m, 0.1, 0.0, 0.0, 0.5), &[0.4, 0.6, 0.6, 0.4]);
    // A table for another frame, or with NaN, is refused and the old one kept.
    assert!(!m.load_factors(FactorTable::new(&rows[..3]).unwrap()));
    let mut bad = rows.clone();
    bad[1].yaw = f32::NAN;
    assert!(!m.load_factors(FactorTable::new(&bad).unwrap()));
    assert_eq!(m.factors().rows()[0].roll, -1.0);
}

#[test]
fn failed_motor_check_flags_an_octa_motor_doing_far_more_than_its_share() {
    let v = Vehicle::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/params/sitl-octa.toml"
    ))
    .unwrap();
    let mut m = Mixer::new(v.nominal_factors(), *v.output_chain(), 1.0 / 400.0);
    // Pitch 0.8 on the plus-octa: motor 1 at 0.9, the mean at 0.5 → balance 1.8 ≥ 1.5 once the
    // 0.5 s filter has caught up.
    for _ in 0..4 {
        run(&mut m, 0.0, 0.8, 0.0, 0.5);
    }
    assert!(m.thrust_balanced(), "the filter needs time");
    for _ in 0..2000 {
        run(&mut m, 0.0, 0.8, 0.0, 0.5);
    }
    assert!(!m.thrust_balanced());
    assert_eq!(m.motor_lost_index(), 0, "motor 1");
    assert!(
        !m.thrust_boost(),
        "the mixer alone never turns thrust boost on"
    );
    for _ in 0..2000 {
        run(&mut m, 0.0, 0.0, 0.0, 0.5);
    }
    assert!(m.thrust_balanced());
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2000))]
    /// Whatever table and demands arrive (finite or not), every PWM the mixer outputs is finite
    /// and inside MOT_PWM_MIN..MOT_PWM_MAX, and the factor table only changes when it is usable.
    #[test]
    fn mixer_outputs_stay_in_range(
        factors in proptest::collection::vec((-5.0f32..5.0, -5.0f32..5.0, -5.0f32..5.0, -1.0f32..2.0), 4),
        roll in proptest::num::f64::ANY,
        pitch in -3.0f64..3.0,
        yaw in proptest::num::f64::ANY,
        throttle in proptest::num::f64::ANY,
    ) {
        let (v, mut m) = quad();
        let rows: Vec<MotorFactors> = factors.iter().map(|&(r, p, y, t)| MotorFactors { roll: r, pitch: p, yaw: y, throttle: t }).collect();
        proptest::prop_assert!(m.load_factors(FactorTable::new(&rows).unwrap()));
        let mut pwm = vec![0.0; 4];
        for _ in 0..3 {
            m.output(&MixerInput { roll, pitch, yaw, throttle, throttle_avg_max: throttle }, 0.5, &mut pwm);
            for p in &pwm {
                proptest::prop_assert!(p.is_finite());
                proptest::prop_assert!(*p >= v.output_chain().pwm_min_us && *p <= v.output_chain().pwm_max_us, "{}", p);
            }
        }
    }
}

#[test]
fn thrust_boost_frees_yaw_from_the_lost_motor() {
    let v = Vehicle::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/params/sitl-octa.toml"
    ))
    .unwrap();
    let mut m = Mixer::new(v.nominal_factors(), *v.output_chain(), 1.0 / 400.0);
    // Plus-octa, pitch 0.8, yaw 0.6, throttle 0.5: rp = (0.4, −0.4, ±0.2828 for 3–6, 0 for 7, 8).
    // Without boost motor 2's lower room (0.5 − 0.4)/0.5 = 0.2 limits yaw to 0.2 (= headroom).
    let off = run(&mut m, 0.0, 0.8, 0.6, 0.5);
    let s = 0.5 * 0.8 * std::f64::consts::FRAC_1_SQRT_2;
    let yaw = 0.2;
    let expect: Vec<f64> = [
        (0.4, -0.5),
        (-0.4, -0.5),
        (s, 0.5),
        (-s, 0.5),
        (s, 0.5),
        (-s, 0.5),
        (0.0, -0.5),
        (0.0, -0.5),
    ]
    .iter()
    .map(|&(rp, yf)| 0.5 + rp + yaw * yf)
    .collect();
    close(&off, &expect);
    assert!(m.limits.yaw);
    // Motor 3 does most (0.5 + 0.2828 + 0.1): the failed-motor check names it. Boost on, ramped
    // over MOT_SPOOL_TIME.
    for _ in 0..2000 {
        run(&mut m, 0.0, 0.8, 0.6, 0.5);
    }
    assert_eq!(m.motor_lost_index(), 2);
    m.set_thrust_boost(true);
    for _ in 0..400 {
        run(&mut m, 0.0, 0.8, 0.6, 0.5);
    }
    assert!(m.thrust_boost(), "unbalanced thrust keeps boost on");
    // Boost raises the yaw floor to 0.5; motor 3's own room (0.2172/0.5 = 0.43) no longer cuts
    // it → yaw 0.5; rp+yaw spans −0.65 (motor 2) to 0.5328 (motor 5; motor 3 excluded); rpy_scale = min(1/1.1828, 0.5/0.65) = 0.76923;
    // outputs 0.5 + 0.76923·(rp + 0.5·yaw factor).
    close(
        &run(&mut m, 0.0, 0.8, 0.6, 0.5),
        &[
            0.615385, 0.0, 0.909879, 0.474736, 0.909879, 0.474736, 0.307692, 0.307692,
        ],
    );
}
