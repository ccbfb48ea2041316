//! The closed loop of the estimator tests: the embedded simulator (src/sim: SITL-like physics
//! and the ArduCopter-faithful controller and mixer) flying params/octocopter.toml, the
//! estimator fed its telemetry at ArduPilot-like rates, and the allocation (src/allocate,
//! eq. 32–33) re-mixing from η̂ at 10 Hz as in the paper (§IV-A), the failed motor's row kept
//! nominal. As the bridge does (run/pipeline.rs), an ambiguous estimate is not acted on and
//! the excitation of estimate/excitation.rs is added to the position controller's
//! feed-forward until it resolves.

#![allow(clippy::needless_range_loop, dead_code)]

use nalgebra::Vector3;
use nfft::allocate::factors::{keep_failed_rows_nominal, table_for};
use nfft::allocate::reference_frames::with_effectiveness;
use nfft::allocate::{Allocator, AllocatorSettings, AxisGains, MaxAuthority, ProgramSettings};
use nfft::estimate::{
    AttitudeSample, Estimate, Estimator, EstimatorConfig, Excitation, ImuSample, MotorOutputs,
    MotorSample, RpmSample, Sample, VehicleParams, VelocitySample,
};
use nfft::model::{FactorTable, Vehicle, MAX_MOTORS};
use nfft::sim::{
    FailureEvent, FailureKind, ImuConfig, SimConfig, SimVehicle, SimVehicleConfig, Trajectory,
    WindConfig,
};

pub const M: usize = 8;

pub fn octocopter() -> Vehicle {
    Vehicle::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/params/octocopter.toml"
    ))
    .expect("vehicle")
}

pub fn estimator_config(vehicle: &Vehicle) -> EstimatorConfig {
    let mut cfg = EstimatorConfig::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/params/estimator.toml"
    )))
    .expect("params/estimator.toml")
    .with_vehicle_drag_prior(vehicle);
    // Tuning scans only: NFFT_TUNE="gamma,w_thrust,w_yaw,omega_f,zeta,xi[,r,q]".
    if let Ok(t) = std::env::var("NFFT_TUNE") {
        let v: Vec<f64> = t.split(',').map(|x| x.parse().expect("number")).collect();
        let e = &mut cfg.effectiveness;
        e.l1_weight = v[0];
        e.row_weights[0] = v[1];
        e.row_weights[3] = v[2];
        e.forgetting_rate_per_s = v[3];
        e.zeta = v[4];
        e.xi = v[5];
        if v.len() > 6 {
            cfg.neural_fly.r = v[6];
            cfg.neural_fly.q = v[7];
        }
    }
    cfg
}

#[derive(Clone, Debug)]
pub struct Flight {
    pub seed: u64,
    pub duration_s: f64,
    pub forward_mps: f64,
    pub wind_ned_mps: Vector3<f64>,
    pub turbulence_mps: f64,
    pub rpm: bool,
    pub failures: Vec<FailureEvent>,
    /// Re-allocate from η̂ (the NFFT loop) instead of flying the nominal mixer throughout.
    pub reallocate: bool,
    /// Replace the trajectory by a figure-8 (aggressive nominal flight).
    pub figure8: Option<(f64, f64)>,
    /// Excite while the identification is ambiguous (estimate/excitation.rs).
    pub excite: bool,
    /// The rotors' drag in the fault model (`effectiveness.rotor_drag`); None: as
    /// params/estimator.toml has it.
    pub rotor_drag: Option<bool>,
}

impl Flight {
    pub fn hover(seed: u64) -> Self {
        Flight {
            seed,
            duration_s: 9.0,
            forward_mps: 0.0,
            wind_ned_mps: Vector3::zeros(),
            turbulence_mps: 0.3,
            rpm: false,
            failures: Vec::new(),
            reallocate: true,
            figure8: None,
            excite: true,
            rotor_drag: None,
        }
    }

    pub fn forward(seed: u64) -> Self {
        Flight {
            forward_mps: 7.5,
            wind_ned_mps: Vector3::new(-2.0, 2.0, 0.0),
            turbulence_mps: 1.0,
            ..Flight::hover(seed)
        }
    }

    /// A failure of any kind from `at_s` on.
    pub fn fail_with(mut self, motor: usize, at_s: f64, kind: FailureKind) -> Self {
        self.failures.push(FailureEvent {
            motor: motor as u8,
            start_s: at_s,
            end_s: None,
            kind,
        });
        self
    }

    pub fn fail(mut self, motor: usize, at_s: f64, eta: f64) -> Self {
        self.failures.push(if eta == 0.0 {
            FailureEvent::complete(motor as u8, at_s, None)
        } else {
            FailureEvent::partial(motor as u8, eta, at_s, None)
        });
        self
    }
}

/// Per IMU update: the time and the estimate, plus the truth.
pub struct Record {
    pub t_s: f64,
    pub est: Estimate,
    pub eta_true: [f64; MAX_MOTORS],
    pub tilt_deg: f64,
    /// Thrust fraction of each motor's current PWM.
    pub u: [f64; MAX_MOTORS],
    /// The excitation was running.
    pub exciting: bool,
    /// The estimator's misfit (weighted, thrust alone) of its own η̂ and of the true η.
    pub misfit_estimate: (f64, f64),
    pub misfit_truth: (f64, f64),
    /// The ceilings ESC rpm put on η̂ at this update (+∞ where it said nothing).
    pub rpm_eta_max: [f64; MAX_MOTORS],
}

pub fn fly(f: &Flight, mut on_update: impl FnMut(&Record)) {
    let vehicle = octocopter();
    let mut sim_cfg = SimConfig {
        seed: f.seed,
        wind: WindConfig {
            steady_ned_mps: f.wind_ned_mps,
            turbulence_std_mps: f.turbulence_mps,
            turbulence_tau_s: 2.0,
        },
        imu: ImuConfig::typical(),
        esc_rpm_per_command: if f.rpm { 15_000.0 } else { 0.0 },
        ..SimConfig::default()
    };
    for e in &f.failures {
        sim_cfg.failures.push(*e);
    }
    let mut sim = SimVehicle::new(
        vehicle.clone(),
        SimVehicleConfig {
            sim: sim_cfg,
            ..SimVehicleConfig::default()
        },
    );
    if let Some((radius_m, period_s)) = f.figure8 {
        sim.set_trajectory(Trajectory::Figure8 {
            center_ned_m: Vector3::new(0.0, 0.0, -10.0),
            radius_m,
            period_s,
            yaw_rad: 0.0,
        });
    } else if f.forward_mps > 0.0 {
        sim.set_trajectory(Trajectory::Velocity {
            velocity_ned_mps: Vector3::new(f.forward_mps, 0.0, 0.0),
            yaw_rad: 0.0,
        });
    }
    let mut cfg = estimator_config(&vehicle);
    if let Some(on) = f.rotor_drag {
        cfg.effectiveness.rotor_drag = on;
    }
    let mut excitation = Excitation::new(cfg.excitation.clone());
    let mut est = Estimator::new(VehicleParams::from_vehicle(&vehicle), cfg).expect("estimator");

    let b0 = vehicle.b0();
    let program = MaxAuthority::new(
        &b0,
        ProgramSettings {
            hover_throttle: vehicle.hover_thrust_fraction(),
            ..ProgramSettings::default()
        },
    )
    .expect("program");
    let nominal_a = program.nominal().clone();
    let mut alloc = Allocator::new(program, Some(nominal_a), AllocatorSettings::default());
    let nominal_table: FactorTable = vehicle.nominal_factors();
    let gains = AxisGains::of(&b0, &nominal_table).expect("gains");
    let mut applied_eta = [1.0; MAX_MOTORS];

    let dt_us = (sim.dt_s() * 1e6).round() as u64;
    let steps = (f.duration_s / sim.dt_s()).round() as u64;
    let mut last_alloc_us = 0;
    for k in 0..steps {
        sim.step();
        let tel = sim.telemetry();
        let t_us = tel.time_us;
        // ArduPilot-like stream rates: IMU 400 Hz, servo outputs and attitude 100 Hz,
        // velocity 50 Hz, ESC telemetry 50 Hz.
        let every = |hz: u64| (k * dt_us) % (1_000_000 / hz) < dt_us;
        if every(100) {
            let mut pwm = [0u16; MAX_MOTORS];
            for i in 0..M {
                pwm[i] = tel.pwm_us[i].round() as u16;
            }
            est.update(&Sample::Motors(MotorSample {
                time_us: t_us,
                outputs: MotorOutputs::PwmUs(pwm),
            }));
            est.update(&Sample::Attitude(AttitudeSample {
                time_us: t_us,
                body_to_ned: tel.attitude,
            }));
        }
        if every(50) {
            est.update(&Sample::Velocity(VelocitySample {
                time_us: t_us,
                velocity_ned_mps: tel.velocity_ned_mps,
            }));
            if let Some(rpm) = tel.rpm {
                let mut r = [f64::NAN; MAX_MOTORS];
                r[..M].copy_from_slice(&rpm[..M]);
                est.update(&Sample::Rpm(RpmSample {
                    time_us: t_us,
                    rpm: r,
                }));
            }
        }
        if !every(400) {
            continue;
        }
        let e = est.update(&Sample::Imu(ImuSample {
            time_us: t_us,
            specific_force_mps2: tel.specific_force_body_mps2,
            gyro_rps: tel.gyro_body_radps,
        }));
        if f.excite {
            sim.set_posvelaccel_offset(
                Vector3::zeros(),
                Vector3::zeros(),
                excitation.step(t_us, e.ambiguous),
            );
        }
        // The allocation follows η̂ at 10 Hz (the paper's Lua-side limit), unless it is
        // ambiguous or in doubt.
        if f.reallocate && !e.ambiguous && !e.doubted && t_us >= last_alloc_us + 100_000 {
            last_alloc_us = t_us;
            if e.eta != applied_eta {
                applied_eta = e.eta;
                if e.eta[..M].iter().all(|&x| x >= 1.0) {
                    sim.set_factor_table(nominal_table);
                } else {
                    let b = with_effectiveness(&b0, &e.eta[..M]);
                    alloc.step(&b);
                    if let Some(a) = alloc.current() {
                        if let Ok(mut table) = table_for(&a.a, &gains) {
                            if keep_failed_rows_nominal(&mut table, &nominal_table, e.failed_mask())
                                .is_ok()
                            {
                                sim.set_factor_table(table);
                            }
                        }
                    }
                }
            }
        }
        let truth = sim.truth();
        let z = truth.state.attitude.transform_vector(&Vector3::z());
        let mut u = [0.0; MAX_MOTORS];
        for i in 0..M {
            u[i] = vehicle.output_chain().pwm_to_thrust_fraction(tel.pwm_us[i]);
        }
        on_update(&Record {
            t_s: t_us as f64 * 1e-6,
            est: e,
            eta_true: truth.eta,
            tilt_deg: z.z.clamp(-1.0, 1.0).acos().to_degrees(),
            u,
            exciting: excitation.active(),
            misfit_estimate: est.effectiveness().misfit(&e.eta_raw),
            misfit_truth: est.effectiveness().misfit(&truth.eta),
            rpm_eta_max: est.last_rpm().eta_max,
        });
    }
}
