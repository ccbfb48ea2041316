//! A small deterministic generator of flight data for the estimator tests: rigid-body octocopter
//! physics (paper's vehicle as the team assumes it), a geometric attitude/velocity controller with
//! ArduCopter-like rate integrators and the nominal pseudo-inverse mixer, first-order motor lag,
//! body-frame linear + quadratic drag, Ornstein–Uhlenbeck gusts, IMU noise, and telemetry streams
//! at ArduPilot-like rates. Failures scale a motor's thrust (and its rpm) from a given time.
//!
//! It does not use the estimator: the estimator only sees the samples it emits.
#![allow(dead_code, clippy::needless_range_loop)]

use nalgebra::{Matrix3, Matrix4xX, Rotation3, UnitQuaternion, Vector3, Vector4};
use nfft::estimate::{
    AttitudeSample, ImuSample, MotThrustCurve, MotorOutputs, MotorSample, RpmSample, Sample,
    VehicleParams, VelocitySample,
};
use nfft::model::MAX_MOTORS;

pub const M: usize = 8;
pub const MASS_KG: f64 = 9.4;
pub const MAX_THRUST_N: f64 = 30.0;
pub const K_Q_M: f64 = 0.016;
pub const TAU_MOTOR_S: f64 = 0.04;
pub const G: f64 = 9.80665;
pub const RPM_FULL: f64 = 9000.0;

/// Motor positions (x, y) in metres and yaw direction, ArduPilot plus-octa numbering.
pub fn geometry() -> [(f64, f64, f64); M] {
    // (angle clockwise from the nose in degrees, radius m, yaw_dir: +1 CCW, −1 CW)
    let spec = [
        (0.0, 0.45, -1.0),
        (180.0, 0.45, -1.0),
        (45.0, 0.785, 1.0),
        (135.0, 0.785, 1.0),
        (-45.0, 0.785, 1.0),
        (-135.0, 0.785, 1.0),
        (-90.0, 0.45, -1.0),
        (90.0, 0.45, -1.0),
    ];
    let mut out = [(0.0, 0.0, 0.0); M];
    for (i, (deg, r, d)) in spec.iter().enumerate() {
        let a = f64::to_radians(*deg);
        out[i] = (r * a.cos(), r * a.sin(), *d);
    }
    out
}

/// B0 per CONVENTIONS.md.
pub fn b0() -> Matrix4xX<f64> {
    let mut b = Matrix4xX::zeros(M);
    for (i, (x, y, d)) in geometry().iter().enumerate() {
        b[(0, i)] = MAX_THRUST_N;
        b[(1, i)] = -y * MAX_THRUST_N;
        b[(2, i)] = x * MAX_THRUST_N;
        b[(3, i)] = d * K_Q_M * MAX_THRUST_N;
    }
    b
}

/// Estimator tuning for the generator's vehicle: the defaults plus a drag prior at about 70 % of
/// the generator's true drag (a trained φ would know it no better).
pub fn config() -> nfft::estimate::EstimatorConfig {
    let mut cfg = nfft::estimate::EstimatorConfig::default();
    cfg.neural_fly.drag_linear_n_per_mps = [0.4, 0.4, 0.6];
    cfg.neural_fly.drag_quadratic_n_per_mps2 = [0.055, 0.055, 0.1];
    // Tuning scans only: NFFT_TUNE="gamma,w_thrust,w_yaw,omega_f,zeta,xi".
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
            e.continuous_l1_weight = v[6];
            e.epsilon = v[7];
            e.p0 = v[8];
        }
    }
    cfg
}

pub fn inertia() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(0.75, 0.75, 1.35))
}

pub fn vehicle() -> VehicleParams {
    VehicleParams {
        b0: b0(),
        mass_kg: MASS_KG,
        inertia_kgm2: inertia(),
        motor_time_constant_s: TAU_MOTOR_S,
        thrust_curve: Box::new(MotThrustCurve::default()),
        esc_rpm: Default::default(),
        // The generator's rotors have no drag of their own.
        rotor_drag: nfft::estimate::rotor_drag::RotorDrag::none(),
    }
}

/// SplitMix64 + Box–Muller: deterministic, no dependency.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
    pub fn vec3(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::new(self.normal(), self.normal(), self.normal()) * sigma
    }
}

#[derive(Clone, Copy, Debug)]
pub struct Failure {
    pub time_s: f64,
    /// 0-based motor index.
    pub motor: usize,
    pub eta: f64,
    /// When set, the motor is back to η = 1 at this time.
    pub recover_s: Option<f64>,
}

#[derive(Clone, Debug)]
pub struct Scenario {
    pub seed: u64,
    pub duration_s: f64,
    /// Cruise velocity NED reached with a ramp over the first 3 s.
    pub cruise_ned_mps: Vector3<f64>,
    pub wind_ned_mps: Vector3<f64>,
    /// Standard deviation of each gust axis, m/s (OU process, 1 s correlation).
    pub gust_mps: f64,
    /// Random velocity manoeuvres: amplitude in m/s (0 = steady flight).
    pub manoeuvre_mps: f64,
    pub failures: Vec<Failure>,
    pub rpm: bool,
    /// Motor outputs as PWM through the MOT_* curve instead of thrust fractions.
    pub pwm: bool,
    pub accel_noise_mps2: f64,
    pub gyro_noise_rps: f64,
    /// Horizontal acceleration limit of the velocity controller (ArduCopter WPNAV_ACCEL-like).
    pub accel_limit_mps2: f64,
}

impl Scenario {
    pub fn hover(seed: u64) -> Self {
        Scenario {
            seed,
            duration_s: 10.0,
            cruise_ned_mps: Vector3::zeros(),
            wind_ned_mps: Vector3::zeros(),
            gust_mps: 0.3,
            manoeuvre_mps: 0.0,
            failures: Vec::new(),
            rpm: false,
            pwm: false,
            accel_noise_mps2: 0.3,
            gyro_noise_rps: 0.01,
            accel_limit_mps2: 3.0,
        }
    }

    /// 7.5 m/s forward flight (north) into a 3 m/s crosswind with gusts.
    pub fn forward(seed: u64) -> Self {
        Scenario {
            cruise_ned_mps: Vector3::new(7.5, 0.0, 0.0),
            wind_ned_mps: Vector3::new(-2.0, 2.0, 0.0),
            gust_mps: 1.0,
            ..Scenario::hover(seed)
        }
    }

    pub fn with_failure(mut self, time_s: f64, motor: usize, eta: f64) -> Self {
        self.failures.push(Failure {
            time_s,
            motor,
            eta,
            recover_s: None,
        });
        self
    }

    pub fn eta_true(&self, t: f64) -> [f64; M] {
        let mut eta = [1.0; M];
        for f in &self.failures {
            if t >= f.time_s && f.recover_s.is_none_or(|r| t < r) {
                eta[f.motor] = f.eta;
            }
        }
        eta
    }
}

/// One sample in time order, with the truth at that time.
pub struct Emitted {
    pub sample: Sample,
    pub t_s: f64,
    pub eta_true: [f64; M],
    /// True aerodynamic force, body frame, N.
    pub aero_body_n: Vector3<f64>,
}

pub struct Flight {
    sc: Scenario,
    rng: Rng,
    b0: Matrix4xX<f64>,
    pinv: nalgebra::Matrix<
        f64,
        nalgebra::Dyn,
        nalgebra::U4,
        nalgebra::VecStorage<f64, nalgebra::Dyn, nalgebra::U4>,
    >,
    curve: MotThrustCurve,
    t_us: u64,
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: UnitQuaternion<f64>,
    w: Vector3<f64>,
    u_cmd: [f64; M],
    u_act: [f64; M],
    gust: Vector3<f64>,
    integ: Vector3<f64>,
    manoeuvre_target: Vector3<f64>,
    queue: std::collections::VecDeque<Emitted>,
    aero_body: Vector3<f64>,
    specific_force: Vector3<f64>,
}

const DT_US: u64 = 500;

impl Flight {
    pub fn new(sc: Scenario) -> Self {
        let b0 = b0();
        let pinv = b0.clone().pseudo_inverse(1e-9).expect("pinv");
        let hover = MASS_KG * G / (M as f64 * MAX_THRUST_N);
        Flight {
            rng: Rng::new(sc.seed),
            sc,
            b0,
            pinv,
            curve: MotThrustCurve::default(),
            t_us: 0,
            p: Vector3::new(0.0, 0.0, -10.0),
            v: Vector3::zeros(),
            q: UnitQuaternion::identity(),
            w: Vector3::zeros(),
            u_cmd: [hover; M],
            u_act: [hover; M],
            gust: Vector3::zeros(),
            integ: Vector3::zeros(),
            manoeuvre_target: Vector3::zeros(),
            queue: Default::default(),
            aero_body: Vector3::zeros(),
            specific_force: Vector3::new(0.0, 0.0, -G),
        }
    }

    pub fn scenario(&self) -> &Scenario {
        &self.sc
    }

    pub fn position_ned(&self) -> Vector3<f64> {
        self.p
    }

    pub fn velocity_ned(&self) -> Vector3<f64> {
        self.v
    }

    pub fn tilt_deg(&self) -> f64 {
        let z = self.q.transform_vector(&Vector3::z());
        z.z.clamp(-1.0, 1.0).acos().to_degrees()
    }

    fn velocity_target(&mut self, t: f64) -> Vector3<f64> {
        let ramp = (t / 3.0).min(1.0);
        let mut v = self.sc.cruise_ned_mps * ramp;
        if self.sc.manoeuvre_mps > 0.0 {
            // A new random target every 2 s, held: steps of velocity are aggressive manoeuvres.
            if self.t_us.is_multiple_of(2_000_000) {
                let a = self.sc.manoeuvre_mps;
                self.manoeuvre_target = Vector3::new(
                    a * (2.0 * self.rng.uniform() - 1.0),
                    a * (2.0 * self.rng.uniform() - 1.0),
                    0.3 * a * (2.0 * self.rng.uniform() - 1.0),
                );
            }
            v += self.manoeuvre_target;
        }
        v
    }

    /// Geometric controller at 400 Hz and the nominal pseudo-inverse mixer.
    fn control(&mut self, t: f64) {
        let v_d = self.velocity_target(t);
        let mut a_cmd = 1.5 * (v_d - self.v);
        a_cmd.z += 1.0
            * (-10.0 - self.p.z)
            * (if self.sc.manoeuvre_mps > 0.0 {
                0.0
            } else {
                1.0
            });
        let lim = self.sc.accel_limit_mps2;
        let horiz = Vector3::new(a_cmd.x, a_cmd.y, 0.0);
        if horiz.norm() > lim {
            let s = lim / horiz.norm();
            a_cmd.x *= s;
            a_cmd.y *= s;
        }
        a_cmd.z = a_cmd.z.clamp(-4.0, 4.0);
        let f_d = MASS_KG * (a_cmd - Vector3::new(0.0, 0.0, G));
        let z_d = -f_d.normalize();
        let x_c = Vector3::x();
        let y_d = z_d.cross(&x_c).normalize();
        let x_d = y_d.cross(&z_d);
        let r_d = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_d, y_d, z_d]));
        let r = self.q.to_rotation_matrix();
        let e_m = r_d.matrix().transpose() * r.matrix() - r.matrix().transpose() * r_d.matrix();
        let e_r = 0.5 * Vector3::new(e_m[(2, 1)], e_m[(0, 2)], e_m[(1, 0)]);
        self.integ += 0.0025 * e_r;
        self.integ = self.integ.map(|x| x.clamp(-0.5, 0.5));
        let j = inertia();
        let alpha = -40.0 * e_r - 12.0 * self.w - 20.0 * self.integ;
        let tau = j * alpha + self.w.cross(&(j * self.w));
        let body_z = r * Vector3::z();
        let thrust = f_d.dot(&-body_z).max(0.0);
        let u = &self.pinv * Vector4::new(thrust, tau.x, tau.y, tau.z);
        for i in 0..M {
            self.u_cmd[i] = u[i].clamp(0.0, 1.0);
        }
    }

    fn physics(&mut self, t: f64) {
        let dt = DT_US as f64 * 1e-6;
        let eta = self.sc.eta_true(t);
        let k = 1.0 - (-dt / TAU_MOTOR_S).exp();
        let mut wrench = Vector4::<f64>::zeros();
        for i in 0..M {
            self.u_act[i] += k * (self.u_cmd[i] - self.u_act[i]);
            let ui = eta[i] * self.u_act[i];
            for r in 0..4 {
                wrench[r] += self.b0[(r, i)] * ui;
            }
        }
        // OU gust, 1 s correlation time.
        let gk = dt / 1.0;
        self.gust += -gk * self.gust + self.rng.vec3(self.sc.gust_mps * (2.0 * gk).sqrt());
        let air_ned = self.v - self.sc.wind_ned_mps - self.gust;
        let air_b = self.q.inverse_transform_vector(&air_ned);
        let c_lin = Vector3::new(0.6, 0.6, 0.9);
        let c_quad = Vector3::new(0.08, 0.08, 0.15);
        let speed = air_b.norm();
        self.aero_body = -c_lin.component_mul(&air_b) - speed * c_quad.component_mul(&air_b);
        // A small unmodelled pitching moment from forward airspeed.
        let aero_moment = Vector3::new(0.0, -0.04 * air_b.x, 0.0);
        let force_b = Vector3::new(0.0, 0.0, -wrench[0]) + self.aero_body;
        self.specific_force = force_b / MASS_KG;
        let acc_ned = self.q.transform_vector(&self.specific_force) + Vector3::new(0.0, 0.0, G);
        let j = inertia();
        let tau = Vector3::new(wrench[1], wrench[2], wrench[3]) + aero_moment;
        let w_dot: Vector3<f64> = j.try_inverse().expect("J") * (tau - self.w.cross(&(j * self.w)));
        self.v += acc_ned * dt;
        self.p += self.v * dt;
        self.w += w_dot * dt;
        self.q *= UnitQuaternion::from_scaled_axis(self.w * dt);
    }

    fn emit(&mut self, t: f64) {
        let eta_true = self.sc.eta_true(t);
        let push =
            |q: &mut std::collections::VecDeque<Emitted>, sample: Sample, aero: Vector3<f64>| {
                q.push_back(Emitted {
                    sample,
                    t_s: t,
                    eta_true,
                    aero_body_n: aero,
                })
            };
        let tu = self.t_us;
        let aero = self.aero_body;
        if tu.is_multiple_of(10_000) {
            let mut outputs = [0.0; MAX_MOTORS];
            outputs[..M].copy_from_slice(&self.u_cmd);
            let outputs = if self.sc.pwm {
                let mut p = [0u16; MAX_MOTORS];
                for i in 0..M {
                    p[i] = self.curve.pwm_us(self.u_cmd[i]).round() as u16;
                }
                MotorOutputs::PwmUs(p)
            } else {
                MotorOutputs::ThrustFraction(outputs)
            };
            push(
                &mut self.queue,
                Sample::Motors(MotorSample {
                    time_us: tu,
                    outputs,
                }),
                aero,
            );
            push(
                &mut self.queue,
                Sample::Attitude(AttitudeSample {
                    time_us: tu,
                    body_to_ned: self.q,
                }),
                aero,
            );
        }
        if tu.is_multiple_of(20_000) {
            let v = self.v + self.rng.vec3(0.05);
            push(
                &mut self.queue,
                Sample::Velocity(VelocitySample {
                    time_us: tu,
                    velocity_ned_mps: v,
                }),
                aero,
            );
            if self.sc.rpm {
                let mut rpm = [f64::NAN; MAX_MOTORS];
                for i in 0..M {
                    rpm[i] = RPM_FULL
                        * (eta_true[i] * self.u_act[i]).max(0.0).sqrt()
                        * (1.0 + 0.01 * self.rng.normal());
                }
                push(
                    &mut self.queue,
                    Sample::Rpm(RpmSample { time_us: tu, rpm }),
                    aero,
                );
            }
        }
        if tu.is_multiple_of(2_500) {
            let imu = ImuSample {
                time_us: tu,
                specific_force_mps2: self.specific_force + self.rng.vec3(self.sc.accel_noise_mps2),
                gyro_rps: self.w + self.rng.vec3(self.sc.gyro_noise_rps),
            };
            push(&mut self.queue, Sample::Imu(imu), aero);
        }
    }
}

impl Iterator for Flight {
    type Item = Emitted;

    fn next(&mut self) -> Option<Emitted> {
        while self.queue.is_empty() {
            let t = self.t_us as f64 * 1e-6;
            if t > self.sc.duration_s {
                return None;
            }
            if self.t_us.is_multiple_of(2_500) {
                self.control(t);
            }
            self.emit(t);
            self.physics(t);
            self.t_us += DT_US;
        }
        self.queue.pop_front()
    }
}
