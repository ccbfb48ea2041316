//! Factor tables from the allocator through the simulator's ArduCopter mixer
//! (src/sim/fc/mixer.rs, AP_MotorsMatrix::output_armed_stabilizing as the sim team wrote it):
//! after each single octocopter failure, the table from `table_for` gives the same wrench per
//! unit of roll, pitch, yaw and throttle demand as the stock table did before the failure.

use nfft::allocate::factors::{keep_failed_rows_nominal, table_for};
use nfft::allocate::reference_frames::with_effectiveness;
use nfft::allocate::{AllocationStage, AxisGains, StageSettings};
use nfft::allocate::{Allocator, AllocatorSettings, MaxAuthority, ProgramSettings};
use nfft::model::{FactorTable, Vehicle};
use nfft::sim::fc::mixer::{Mixer, MixerInput};

fn mixed_wrench(mixer: &mut Mixer, b: &nalgebra::Matrix4xX<f64>, input: MixerInput) -> [f64; 4] {
    let mut pwm = [0.0; 12];
    mixer.output(&input, 0.5, &mut pwm);
    let u = mixer.thrust_out();
    let mut w = [0.0; 4];
    for (r, w) in w.iter_mut().enumerate() {
        *w = u.iter().enumerate().map(|(i, u)| b[(r, i)] * u).sum();
    }
    w
}

fn input(throttle: f64, roll: f64, pitch: f64, yaw: f64) -> MixerInput {
    MixerInput {
        roll,
        pitch,
        yaw,
        throttle,
        throttle_avg_max: throttle,
    }
}

#[test]
fn every_single_failure_keeps_the_stock_gains_through_the_sim_mixer() {
    let v = Vehicle::load("params/octocopter.toml").unwrap();
    let b0 = v.b0();
    let stock: FactorTable = v.nominal_factors();
    let gains = AxisGains::of(&b0, &stock).unwrap();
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
    let demands = [
        input(0.40, 0.05, -0.03, 0.02),
        input(0.45, -0.04, 0.06, -0.03),
        input(0.38, 0.0, 0.0, 0.04),
    ];

    let mut stock_mixer = Mixer::new(stock, *v.output_chain(), 0.0025);
    let stock_wrench: Vec<[f64; 4]> = demands
        .iter()
        .map(|d| mixed_wrench(&mut stock_mixer, &b0, *d))
        .collect();
    for (d, w) in demands.iter().zip(&stock_wrench) {
        let wanted = [
            gains.per_unit[0] * d.throttle,
            gains.per_unit[1] * d.roll,
            gains.per_unit[2] * d.pitch,
            gains.per_unit[3] * d.yaw,
        ];
        for c in 0..4 {
            assert!(
                (w[c] - wanted[c]).abs() < 1e-4 * gains.per_unit[c],
                "stock axis {c}: {} vs {}",
                w[c],
                wanted[c]
            );
        }
    }

    for failed in 0..8 {
        let mut eta = [1.0; 8];
        eta[failed] = 0.0;
        let b = with_effectiveness(&b0, &eta);
        assert!(alloc.step(&b).is_new(), "motor {}", failed + 1);
        for persistent in [false, true] {
            let mut table = table_for(&alloc.current().unwrap().a, &gains).unwrap();
            if persistent {
                keep_failed_rows_nominal(&mut table, &stock, 1 << failed).unwrap();
            }
            let mut mixer = Mixer::new(stock, *v.output_chain(), 0.0025);
            assert!(
                mixer.load_factors(table),
                "the sim's load_factors refused the table"
            );
            for (d, w0) in demands.iter().zip(&stock_wrench) {
                let w = mixed_wrench(&mut mixer, &b, *d);
                for c in 0..4 {
                    assert!(
                        (w[c] - w0[c]).abs() < 1e-4 * gains.per_unit[c],
                        "motor {} out (persistent {persistent}), axis {c}: {} after vs {} before",
                        failed + 1,
                        w[c],
                        w0[c]
                    );
                }
                assert!(
                    !mixer.limits.roll && !mixer.limits.pitch && !mixer.limits.yaw,
                    "saturated: {:?}",
                    mixer.limits
                );
            }
        }
    }
}

#[test]
fn the_stage_table_loads_into_the_sim_mixer() {
    let v = Vehicle::load("params/octocopter.toml").unwrap();
    let settings = StageSettings {
        program: ProgramSettings {
            hover_throttle: v.hover_thrust_fraction(),
            ..ProgramSettings::default()
        },
        ..StageSettings::default()
    };
    let mut stage = AllocationStage::new(&v.b0(), &v.nominal_factors(), settings).unwrap();
    let mut eta = [1.0; 8];
    eta[5] = 0.0;
    let out = stage.step(&eta);
    assert!(out.decision.is_new());
    let mut mixer = Mixer::new(v.nominal_factors(), *v.output_chain(), 0.0025);
    assert!(mixer.load_factors(out.table));
    assert_eq!(
        mixer.factors(),
        &out.table,
        "load_factors must copy the table as given"
    );
}
