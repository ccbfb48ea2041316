//! Which failure-aware mixer holds yaw in forward flight with motor 6 (rear-left outboard) dead?
//!
//! Flies the embedded octocopter in-process (no bridge, no Lua) at hover and at 7.5 m/s, kills
//! motor 6, loads each candidate table 0.2 s later, and prints the peak yaw excursion. Columns
//! of A are independent right-inverse columns (B·a_c = e_c), so they can be mixed across methods.
//!
//! usage: cargo run --release --example forward_flight_yaw

use nfft::allocate::factors::{keep_failed_rows_nominal, table_for, AxisGains};
use nfft::allocate::{
    AllocationMatrix, Allocator, AllocatorSettings, BaselineSettings, MaxAuthority, Method,
    MinimumNormYaw, ProgramSettings, PseudoInverse,
};
use nfft::model::vehicle::GRAVITY_MSS;
use nfft::model::{FactorTable, Vehicle};
use nfft::sim::{FailureEvent, SimVehicle, SimVehicleConfig, Trajectory};

const FAILED: usize = 6;

fn allocation<M: Method>(
    method: M,
    v: &Vehicle,
    nominal: Option<AllocationMatrix>,
) -> AllocationMatrix {
    let mut al = Allocator::new(method, nominal, AllocatorSettings::default());
    let mut b = v.b0();
    b.column_mut(FAILED - 1).fill(0.0);
    let decision = al.step(&b);
    assert!(decision.is_new(), "{decision:?}");
    al.current().expect("an allocation").a.clone()
}

fn table(a: &AllocationMatrix, v: &Vehicle) -> FactorTable {
    let nominal = v.nominal_factors();
    let mut t = table_for(a, &AxisGains::of(&v.b0(), &nominal).unwrap()).unwrap();
    keep_failed_rows_nominal(&mut t, &nominal, 1 << (FAILED - 1)).unwrap();
    t
}

fn peak_yaw_deg(v: &Vehicle, t: Option<FactorTable>, speed_mps: f64) -> f64 {
    let mut sv = SimVehicle::new(v.clone(), SimVehicleConfig::default());
    sv.set_trajectory(Trajectory::Velocity {
        velocity_ned_mps: nalgebra::Vector3::new(speed_mps, 0.0, 0.0),
        yaw_rad: 0.0,
    });
    sv.run_for(8.0);
    sv.inject_failure(FailureEvent::complete(FAILED as u8, sv.time_s(), None));
    let mut peak = 0.0f64;
    for k in 0..1000 {
        if k == 40 {
            if let Some(t) = t {
                sv.set_factor_table(t);
            }
        }
        sv.run_for(0.005);
        peak = peak.max(sv.telemetry().attitude.euler_angles().2.to_degrees().abs());
    }
    peak
}

fn main() {
    let v = Vehicle::load("params/octocopter.toml").unwrap();
    let b0 = v.b0();
    let lp_method = MaxAuthority::new(
        &b0,
        ProgramSettings {
            hover_throttle: v.hover_thrust_fraction(),
            ..Default::default()
        },
    )
    .unwrap();
    let a0 = lp_method.nominal().clone();
    let lp = allocation(lp_method, &v, Some(a0));
    let pinv = allocation(
        PseudoInverse::new(
            &b0,
            BaselineSettings {
                hover_thrust_n: v.mass_kg() * GRAVITY_MSS,
                max_condition: 1e4,
            },
        ),
        &v,
        None,
    );
    let lp_method = MaxAuthority::new(
        &b0,
        ProgramSettings {
            hover_throttle: v.hover_thrust_fraction(),
            ..Default::default()
        },
    )
    .unwrap();
    let a0 = lp_method.nominal().clone();
    let lp_pinv_yaw = allocation(MinimumNormYaw::new(lp_method), &v, Some(a0));
    for speed in [0.0, 7.5] {
        println!(
            "{speed:>4} m/s  nominal mixer                 peak yaw {:5.1}°",
            peak_yaw_deg(&v, None, speed)
        );
        println!(
            "{speed:>4} m/s  LP (eq. 32-33)                peak yaw {:5.1}°",
            peak_yaw_deg(&v, Some(table(&lp, &v)), speed)
        );
        println!(
            "{speed:>4} m/s  pseudo-inverse                peak yaw {:5.1}°",
            peak_yaw_deg(&v, Some(table(&pinv, &v)), speed)
        );
        println!(
            "{speed:>4} m/s  LP + minimum-norm yaw (checked) peak yaw {:5.1}°",
            peak_yaw_deg(&v, Some(table(&lp_pinv_yaw, &v)), speed)
        );
    }
}
