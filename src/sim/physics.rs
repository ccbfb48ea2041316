//! The simulated airframe: rotors with lag and failures, drag, wind, IMU and ESC rpm, on a
//! 6-DoF rigid body integrated with RK4. The rotor and drag models follow ArduPilot SITL
//! (libraries/SITL/SIM_Motor.cpp, SIM_Frame.cpp), so `params/sitl-octa.toml` flies like SITL's
//! `octa`; the constants come from the vehicle file.

use nalgebra::{Matrix3, Vector3};

use super::failure::FailureScript;
use super::rigid_body::{rk4_step, BodyState, MassProps, Wrench};
use super::rng::Rng;
use super::wind::{Wind, WindConfig};
use crate::model::vehicle::Aero;
use crate::model::{OutputChain, Rotor, Vehicle, YawTorqueModel, MAX_MOTORS};

/// IMU error model: white noise plus a constant bias drawn from the seed plus a random walk.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImuConfig {
    pub gyro_noise_std_radps: f64,
    pub accel_noise_std_mps2: f64,
    pub gyro_bias_std_radps: f64,
    pub accel_bias_std_mps2: f64,
    /// Bias random walk, per √s.
    pub gyro_bias_walk_radps: f64,
    pub accel_bias_walk_mps2: f64,
}

impl ImuConfig {
    /// A MEMS IMU of the Cube's class.
    pub fn typical() -> ImuConfig {
        ImuConfig {
            gyro_noise_std_radps: 0.005,
            accel_noise_std_mps2: 0.05,
            gyro_bias_std_radps: 0.002,
            accel_bias_std_mps2: 0.05,
            gyro_bias_walk_radps: 1e-4,
            accel_bias_walk_mps2: 1e-3,
        }
    }
}

#[derive(Clone, Debug)]
pub struct SimConfig {
    /// Physics rate; SITL runs at 1200 Hz (SIM_RATE_HZ).
    pub physics_rate_hz: f64,
    pub seed: u64,
    pub wind: WindConfig,
    pub imu: ImuConfig,
    /// ESC telemetry rpm per unit throttle ratio; 0 turns ESC telemetry off. SITL reports
    /// command · SIM_VIB_MOT_MAX · 60 (250 → 15000).
    pub esc_rpm_per_command: f64,
    pub failures: FailureScript,
    /// Height of flat ground as NED z (0: the origin's level); `None`: no ground.
    pub ground_z_ned_m: Option<f64>,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            physics_rate_hz: 1200.0,
            seed: 1,
            wind: WindConfig::default(),
            imu: ImuConfig::default(),
            esc_rpm_per_command: 15_000.0,
            ground_z_ned_m: Some(0.0),
            failures: FailureScript::default(),
        }
    }
}

/// What really happened, for tests, the estimator's ground truth and the demo's plots.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimTruth {
    /// Effectiveness of each motor: actual thrust over the thrust the same PWM gives a healthy
    /// motor (paper eq. 4). 1 for motors that do not exist.
    pub eta: [f64; MAX_MOTORS],
    pub thrust_n: [f64; MAX_MOTORS],
    /// Throttle ratio each motor is running at after lag and slew.
    pub throttle_ratio: [f64; MAX_MOTORS],
    /// Aerodynamic force beyond ideal rotor thrust (body and rotor drag, inflow thrust loss),
    /// the residual Neural-Fly learns. NED and body axes, N.
    pub aero_force_ned_n: Vector3<f64>,
    pub aero_force_body_n: Vector3<f64>,
    pub wind_ned_mps: Vector3<f64>,
    pub state: BodyState,
    /// True specific force in body axes (no noise, no bias), m/s².
    pub specific_force_body_mps2: Vector3<f64>,
}

/// What the sensors read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimSensors {
    pub time_us: u64,
    pub specific_force_body_mps2: Vector3<f64>,
    pub gyro_body_radps: Vector3<f64>,
    /// ESC rpm, when `esc_rpm_per_command` > 0.
    pub rpm: Option<[f64; MAX_MOTORS]>,
}

#[derive(Clone, Debug)]
pub struct Sim {
    rotors: Vec<Rotor>,
    chain: OutputChain,
    aero: Aero,
    yaw_model: YawTorqueModel,
    mass: MassProps,
    cfg: SimConfig,
    dt_s: f64,
    step_count: u64,
    state: BodyState,
    /// Lagged throttle ratio per motor, with and without the failure's PWM multiplier.
    ratio: [f64; MAX_MOTORS],
    ratio_healthy: [f64; MAX_MOTORS],
    rng: Rng,
    wind: Wind,
    gyro_bias: Vector3<f64>,
    accel_bias: Vector3<f64>,
    truth: SimTruth,
    sensors: SimSensors,
    on_ground: bool,
}

/// Per-step inputs the force model needs, fixed over one RK4 step.
struct RotorDrive<'a> {
    rotors: &'a [Rotor],
    aero: &'a Aero,
    yaw_model: YawTorqueModel,
    inertia: Matrix3<f64>,
    ratio: &'a [f64; MAX_MOTORS],
    scale: &'a [f64; MAX_MOTORS],
    wind_ned: Vector3<f64>,
}

struct Forces {
    wrench: Wrench,
    aero_body: Vector3<f64>,
    thrust_n: [f64; MAX_MOTORS],
}

impl RotorDrive<'_> {
    fn forces(&self, s: &BodyState) -> Forces {
        let vel_air_b = s.attitude.inverse() * (s.velocity_ned_mps - self.wind_ned);
        let om = s.rate_body_radps;
        let mut f = Vector3::zeros();
        let mut tq = Vector3::zeros();
        let mut aero = Vector3::zeros();
        let mut thrust_n = [0.0; MAX_MOTORS];
        for (i, r) in self.rotors.iter().enumerate() {
            let c = self.ratio[i];
            let e = r.prop_expo;
            let curve = (1.0 - e) * c + e * c * c;
            let motor_vel = vel_air_b + om.cross(&r.position_m);
            // Inflow from above (along the thrust axis) eats into the outflow (SIM_Motor calc_thrust).
            let inflow = if self.aero.outflow_velocity_max_mps > 0.0 {
                let v_in = motor_vel.dot(&r.thrust_axis).max(0.0);
                (v_in / self.aero.outflow_velocity_max_mps).powi(2)
            } else {
                0.0
            };
            let ideal = self.scale[i] * r.max_thrust_n * curve;
            let t = self.scale[i] * r.max_thrust_n * (curve - inflow);
            thrust_n[i] = t;
            let mut fi = r.thrust_axis * t;
            // Momentum drag: grows with airspeed and with √thrust (SIM_Motor.cpp).
            let drag = -motor_vel * (self.aero.rotor_drag_k * fi.norm().sqrt());
            fi += drag;
            aero += drag + r.thrust_axis * (t - ideal);
            let k = match self.yaw_model {
                YawTorqueModel::Constant => r.k_q_m,
                YawTorqueModel::SitlCommandScaled => r.k_q_m * c,
            };
            tq += r.position_m.cross(&fi) - r.thrust_axis * (r.spin.yaw_dir() * k * t);
            f += fi;
        }
        let q = 0.5 * self.aero.air_density_kg_m3 * self.aero.body_drag_area_m2;
        let body_drag = -vel_air_b.component_mul(&vel_air_b.abs()) * q;
        f += body_drag;
        aero += body_drag;
        // Rotational air resistance as SIM_Frame.cpp applies it: angular acceleration −k·ω.
        tq -= self.inertia * om * self.aero.rotational_damping_per_s;
        Forces {
            wrench: Wrench {
                force_body_n: f,
                torque_body_nm: tq,
            },
            aero_body: aero,
            thrust_n,
        }
    }
}

impl Sim {
    pub fn new(vehicle: &Vehicle, cfg: SimConfig, initial: BodyState) -> Sim {
        let inertia = vehicle.inertia();
        let mass = MassProps {
            mass_kg: vehicle.mass_kg(),
            inertia,
            inertia_inv: inertia.try_inverse().unwrap_or_else(Matrix3::identity),
        };
        let rate = if cfg.physics_rate_hz.is_finite() && cfg.physics_rate_hz >= 400.0 {
            cfg.physics_rate_hz
        } else {
            1200.0
        };
        let mut rng = Rng::new(cfg.seed);
        let gb = cfg.imu.gyro_bias_std_radps;
        let ab = cfg.imu.accel_bias_std_mps2;
        let gyro_bias = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * gb;
        let accel_bias = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * ab;
        // Start each motor at the hover ratio, as if it had been flying.
        let mut ratio = [0.0; MAX_MOTORS];
        for (i, r) in ratio.iter_mut().enumerate().take(vehicle.motor_count()) {
            *r = vehicle.throttle_ratio_for(i, vehicle.hover_thrust_fraction());
        }
        let wind = Wind::new(cfg.wind);
        let truth = SimTruth {
            eta: [1.0; MAX_MOTORS],
            thrust_n: [0.0; MAX_MOTORS],
            throttle_ratio: ratio,
            aero_force_ned_n: Vector3::zeros(),
            aero_force_body_n: Vector3::zeros(),
            wind_ned_mps: wind.now(),
            state: initial,
            specific_force_body_mps2: Vector3::new(0.0, 0.0, -crate::model::vehicle::GRAVITY_MSS),
        };
        let sensors = SimSensors {
            time_us: 0,
            specific_force_body_mps2: truth.specific_force_body_mps2,
            gyro_body_radps: Vector3::zeros(),
            rpm: None,
        };
        Sim {
            rotors: vehicle.rotors().to_vec(),
            chain: *vehicle.output_chain(),
            aero: vehicle.aero,
            yaw_model: vehicle.yaw_torque_model,
            mass,
            cfg,
            dt_s: 1.0 / rate,
            step_count: 0,
            state: initial,
            ratio,
            ratio_healthy: ratio,
            rng,
            wind,
            gyro_bias,
            accel_bias,
            truth,
            sensors,
            on_ground: false,
        }
    }

    /// A released parachute: its drag area joins the body's on every axis. A stand-in for
    /// SITL's own parachute model (the canopy's pull on the attitude is not modelled).
    pub fn deploy_parachute(&mut self, drag_area_m2: f64) {
        if drag_area_m2.is_finite() && drag_area_m2 > 0.0 {
            self.aero.body_drag_area_m2 += drag_area_m2;
        }
    }

    /// True while the body rests on the ground.
    pub fn on_ground(&self) -> bool {
        self.on_ground
    }

    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    pub fn time_s(&self) -> f64 {
        self.step_count as f64 * self.dt_s
    }

    pub fn time_us(&self) -> u64 {
        (self.time_s() * 1e6).round() as u64
    }

    pub fn motor_count(&self) -> usize {
        self.rotors.len()
    }

    pub fn state(&self) -> &BodyState {
        &self.state
    }

    pub fn truth(&self) -> &SimTruth {
        &self.truth
    }

    pub fn sensors(&self) -> &SimSensors {
        &self.sensors
    }

    pub fn failures(&self) -> &FailureScript {
        &self.cfg.failures
    }

    pub fn failures_mut(&mut self) -> &mut FailureScript {
        &mut self.cfg.failures
    }

    /// Puts the body somewhere else (tests, scenario set-up).
    pub fn set_state(&mut self, s: BodyState) {
        self.state = s;
        self.truth.state = s;
    }

    /// Advances one physics step with the flight controller's PWM outputs (index i = SERVO i+1).
    /// Missing or non-finite PWM reads as MOT_PWM_MIN, the motor stopped.
    #[allow(clippy::needless_range_loop)]
    pub fn step(&mut self, pwm_us: &[f64]) {
        let n = self.rotors.len();
        let t = self.time_s();
        let dt = self.dt_s;
        let mut scale = [1.0; MAX_MOTORS];
        let mut mult = [1.0; MAX_MOTORS];
        let mut slowed = [1.0; MAX_MOTORS];
        self.cfg.failures.thrust_scale(t, &mut scale);
        self.cfg.failures.pwm_multiplier(t, &mut mult);
        self.cfg.failures.slowed(t, &mut slowed);
        for i in 0..n {
            let pwm = pwm_us
                .get(i)
                .copied()
                .filter(|p| p.is_finite())
                .unwrap_or(self.chain.pwm_min_us);
            let failed_pwm = self.chain.pwm_min_us + (pwm - self.chain.pwm_min_us) * mult[i];
            let r = &self.rotors[i];
            let alpha = if r.time_constant_s > 0.0 {
                1.0 - (-dt / r.time_constant_s).exp()
            } else {
                1.0
            };
            let slew = if r.slew_max_per_s > 0.0 {
                r.slew_max_per_s * dt
            } else {
                f64::INFINITY
            };
            let e = r.prop_expo;
            for (cmd, state, kept) in [
                (failed_pwm, &mut self.ratio[i], slowed[i]),
                (pwm, &mut self.ratio_healthy[i], 1.0),
            ] {
                let mut target = self.chain.pwm_to_throttle_ratio(cmd);
                if kept < 1.0 {
                    target = speed_for_thrust(e, kept * thrust_curve(e, target));
                }
                let limited = target.clamp(*state - slew, *state + slew);
                *state += alpha * (limited - *state);
            }
        }
        let wind_ned = self.wind.step(dt, &mut self.rng);
        let drive = RotorDrive {
            rotors: &self.rotors,
            aero: &self.aero,
            yaw_model: self.yaw_model,
            inertia: self.mass.inertia,
            ratio: &self.ratio,
            scale: &scale,
            wind_ned,
        };
        let (next, f) = rk4_step(&self.state, &self.mass, dt, |s| {
            let f = drive.forces(s);
            (f.wrench, f)
        });
        self.state = next;
        self.step_count += 1;
        let mut f = f;
        self.on_ground = false;
        if let Some(g) = self.cfg.ground_z_ned_m {
            // Flat, rigid, no bounce: the body rests level where it touched (a landed copter).
            if self.state.position_ned_m.z >= g && !(self.state.velocity_ned_mps.z < 0.0) {
                let (_, _, yaw) = self.state.attitude.euler_angles();
                self.state.position_ned_m.z = g;
                self.state.velocity_ned_mps = Vector3::zeros();
                self.state.rate_body_radps = Vector3::zeros();
                self.state.attitude = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
                // The ground carries whatever the rotors do not: the IMU reads 1 g up.
                f.wrench.force_body_n = Vector3::new(
                    0.0,
                    0.0,
                    -self.mass.mass_kg * crate::model::vehicle::GRAVITY_MSS,
                );
                self.on_ground = true;
            }
        }

        let mut eta = [1.0; MAX_MOTORS];
        for (i, e) in eta.iter_mut().enumerate().take(n) {
            let ex = self.rotors[i].prop_expo;
            let curve = |c: f64| thrust_curve(ex, c);
            let healthy = curve(self.ratio_healthy[i]);
            *e = if healthy > 1e-9 {
                (scale[i] * curve(self.ratio[i]) / healthy).clamp(0.0, 1.0)
            } else {
                scale[i]
            };
        }
        let sf = f.wrench.force_body_n / self.mass.mass_kg;
        self.truth = SimTruth {
            eta,
            thrust_n: f.thrust_n,
            throttle_ratio: self.ratio,
            aero_force_ned_n: self.state.attitude * f.aero_body,
            aero_force_body_n: f.aero_body,
            wind_ned_mps: wind_ned,
            state: self.state,
            specific_force_body_mps2: sf,
        };

        let imu = self.cfg.imu;
        let sq = dt.sqrt();
        if imu.gyro_bias_walk_radps > 0.0 || imu.accel_bias_walk_mps2 > 0.0 {
            for k in 0..3 {
                self.gyro_bias[k] += imu.gyro_bias_walk_radps * sq * self.rng.normal();
                self.accel_bias[k] += imu.accel_bias_walk_mps2 * sq * self.rng.normal();
            }
        }
        let mut gyro = self.state.rate_body_radps + self.gyro_bias;
        let mut accel = sf + self.accel_bias;
        if imu.gyro_noise_std_radps > 0.0 || imu.accel_noise_std_mps2 > 0.0 {
            for k in 0..3 {
                gyro[k] += imu.gyro_noise_std_radps * self.rng.normal();
                accel[k] += imu.accel_noise_std_mps2 * self.rng.normal();
            }
        }
        let rpm = (self.cfg.esc_rpm_per_command > 0.0).then(|| {
            let mut rpm = [0.0; MAX_MOTORS];
            for i in 0..n {
                // A dead motor stops; a damaged propeller still turns at its commanded speed.
                rpm[i] = if scale[i] > 0.0 {
                    self.ratio[i] * self.cfg.esc_rpm_per_command
                } else {
                    0.0
                };
            }
            rpm
        });
        self.sensors = SimSensors {
            time_us: self.time_us(),
            specific_force_body_mps2: accel,
            gyro_body_radps: gyro,
            rpm,
        };
    }
}

/// A rotor's thrust per unit of its maximum at throttle ratio c (SIM_Motor.cpp).
fn thrust_curve(expo: f64, c: f64) -> f64 {
    (1.0 - expo) * c + expo * c * c
}

/// The throttle ratio at which a rotor makes `thrust` of its maximum: `thrust_curve`'s inverse.
fn speed_for_thrust(expo: f64, thrust: f64) -> f64 {
    let thrust = thrust.max(0.0);
    if expo.abs() < 1e-9 {
        return thrust;
    }
    let b = 1.0 - expo;
    ((b * b + 4.0 * expo * thrust).max(0.0).sqrt() - b) / (2.0 * expo)
}
