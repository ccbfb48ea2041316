//! Residual measurement: what the aircraft did against what the nominal model f(x) + B0·u says
//! it should have done (paper eq. 1–2).
//!
//! y = [T_meas − T_nom, τ_meas − τ_nom] with
//!   T_meas = −m·f_z (specific force along body z; thrust acts along −z),
//!   τ_meas = J·ω̇ + ω × Jω (Euler's equation),
//!   [T_nom, τ_nom] = B0·u.
//! The 3-D residual force that Neural-Fly learns is F = m·f + (0, 0, T_nom), in the body frame:
//! the measured non-gravitational force minus the nominal thrust vector.
//!
//! Alignment: the commanded u goes through a first-order motor lag (the vehicle's time
//! constant) sampled at IMU time. Every channel — gyro, specific force and lagged u — then goes
//! through the same two low-pass stages, the gyro being differentiated between them, so that
//! measurement and regressor see the same delay.

use nalgebra::{Matrix3, Matrix4xX, UnitQuaternion, Vector3, Vector4};
use thiserror::Error;

use super::config::ResidualConfig;
use super::sample::{ImuSample, MotorOutputs, Sample};
use super::thrust_curve::PwmToThrust;
use crate::model::MAX_MOTORS;

/// A stream the residual needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    Imu,
    Attitude,
    Velocity,
    Motors,
    Rpm,
    TrackingError,
}

/// Why an input was not used. Every skipped sample is reported with one of these.
#[derive(Clone, Copy, Debug, PartialEq, Error)]
pub enum Skip {
    #[error("{0:?} sample holds a non-finite value")]
    NonFinite(Stream),
    #[error("{stream:?} sample at {time_us} µs is not after the previous one at {previous_us} µs")]
    NonMonotonicTime {
        stream: Stream,
        time_us: u64,
        previous_us: u64,
    },
    #[error("IMU gap of {gap_us} µs (limit {limit_us} µs): filters restarted")]
    ImuGap { gap_us: u64, limit_us: u64 },
    #[error("no {0:?} sample received yet")]
    Missing(Stream),
    #[error("{stream:?} sample is {age_us} µs old (limit {limit_us} µs)")]
    Stale {
        stream: Stream,
        age_us: u64,
        limit_us: u64,
    },
    #[error("filters starting")]
    Warmup,
}

#[derive(Debug, Error, PartialEq)]
pub enum VehicleError {
    #[error("vehicle: expected 1..={MAX_MOTORS} motors in B0, got {0}")]
    MotorCount(usize),
    #[error("vehicle: {field}: expected a finite value > 0, got {value}")]
    NotPositive { field: &'static str, value: f64 },
    #[error("vehicle: B0 holds a non-finite entry")]
    NonFiniteB0,
}

/// What the residual needs to know about the vehicle.
pub struct VehicleParams {
    pub b0: Matrix4xX<f64>,
    pub mass_kg: f64,
    pub inertia_kgm2: Matrix3<f64>,
    pub motor_time_constant_s: f64,
    /// Turns PWM outputs into thrust fractions.
    pub thrust_curve: Box<dyn PwmToThrust + Send + Sync>,
    /// How ESC rpm relates to thrust (the vehicle file's `[esc_rpm]`).
    pub esc_rpm: super::rpm::EscRpmParams,
    /// The rotors' drag law, which the fault model's columns carry (estimate/rotor_drag.rs).
    pub rotor_drag: super::rotor_drag::RotorDrag,
}

impl VehicleParams {
    /// From the vehicle file's model (params/*.toml): B0, mass, inertia, the mean rotor time
    /// constant and the MOT_* output chain.
    pub fn from_vehicle(vehicle: &crate::model::Vehicle) -> Self {
        let rotors = vehicle.rotors();
        let tau =
            rotors.iter().map(|r| r.time_constant_s).sum::<f64>() / rotors.len().max(1) as f64;
        VehicleParams {
            b0: vehicle.b0(),
            mass_kg: vehicle.mass_kg(),
            inertia_kgm2: vehicle.inertia(),
            // A rotor without lag (0 in the file) still takes one IMU sample to show.
            motor_time_constant_s: tau.max(1e-3),
            thrust_curve: Box::new(*vehicle.output_chain()),
            esc_rpm: super::rpm::EscRpmParams::from_vehicle(vehicle),
            rotor_drag: super::rotor_drag::RotorDrag::from_vehicle(vehicle),
        }
    }

    pub fn motor_count(&self) -> usize {
        self.b0.ncols()
    }

    pub fn validate(&self) -> Result<(), VehicleError> {
        let m = self.b0.ncols();
        if m == 0 || m > MAX_MOTORS {
            return Err(VehicleError::MotorCount(m));
        }
        if self.b0.iter().any(|v| !v.is_finite()) {
            return Err(VehicleError::NonFiniteB0);
        }
        for (field, value) in [
            ("mass_kg", self.mass_kg),
            ("motor_time_constant_s", self.motor_time_constant_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(VehicleError::NotPositive { field, value });
            }
        }
        for i in 0..3 {
            let value = self.inertia_kgm2[(i, i)];
            if !(value.is_finite() && value > 0.0) {
                return Err(VehicleError::NotPositive {
                    field: "inertia_kgm2 diagonal",
                    value,
                });
            }
        }
        Ok(())
    }
}

/// One residual, aligned at an IMU time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResidualMeasurement {
    pub time_us: u64,
    pub dt_s: f64,
    /// y: residual [thrust N, roll N·m, pitch N·m, yaw N·m].
    pub wrench: Vector4<f64>,
    /// Residual force in the body frame, N (what Neural-Fly's φâ models).
    pub force_body_n: Vector3<f64>,
    /// Regressor thrust fractions: lagged and filtered like the measurement.
    pub u_filtered: [f64; MAX_MOTORS],
    /// Lagged but unfiltered thrust fractions (what the rotors are doing now).
    pub u_lagged: [f64; MAX_MOTORS],
    /// The last thrust command itself, unlagged.
    pub u_command: [f64; MAX_MOTORS],
    /// Last PWM command, µs (0 when the motors came as thrust fractions).
    pub pwm_us: [f64; MAX_MOTORS],
    pub body_to_ned: UnitQuaternion<f64>,
    pub velocity_ned_mps: Vector3<f64>,
    /// Latest ESC rpm when fresh.
    pub rpm: Option<[f64; MAX_MOTORS]>,
    /// Composite tracking error s, NED, when fresh.
    pub tracking_error_ned: Option<Vector3<f64>>,
}

#[derive(Clone, Copy)]
struct Held<T> {
    time_us: u64,
    value: T,
}

/// Turns streams into residuals. Owns the filter states.
pub struct ResidualMeter {
    cfg: ResidualConfig,
    m: usize,
    b0: [[f64; 4]; MAX_MOTORS],
    mass_kg: f64,
    inertia: Matrix3<f64>,
    tau_motor_s: f64,
    curve: Box<dyn PwmToThrust + Send + Sync>,

    motors: Option<Held<([f64; MAX_MOTORS], [f64; MAX_MOTORS])>>,
    attitude: Option<Held<UnitQuaternion<f64>>>,
    velocity: Option<Held<Vector3<f64>>>,
    rpm: Option<Held<[f64; MAX_MOTORS]>>,
    tracking: Option<Held<Vector3<f64>>>,

    last_imu_us: Option<u64>,
    primed: bool,
    u_lag: [f64; MAX_MOTORS],
    gyro_a: Vector3<f64>,
    force_a: Vector3<f64>,
    u_a: [f64; MAX_MOTORS],
    gyro_dot_b: Vector3<f64>,
    force_b: Vector3<f64>,
    u_b: [f64; MAX_MOTORS],
}

impl ResidualMeter {
    pub fn new(vehicle: VehicleParams, cfg: ResidualConfig) -> Result<Self, VehicleError> {
        vehicle.validate()?;
        let m = vehicle.motor_count();
        let mut b0 = [[0.0; 4]; MAX_MOTORS];
        for (i, col) in b0.iter_mut().enumerate().take(m) {
            for (r, v) in col.iter_mut().enumerate() {
                *v = vehicle.b0[(r, i)];
            }
        }
        Ok(ResidualMeter {
            cfg,
            m,
            b0,
            mass_kg: vehicle.mass_kg,
            inertia: vehicle.inertia_kgm2,
            tau_motor_s: vehicle.motor_time_constant_s,
            curve: vehicle.thrust_curve,
            motors: None,
            attitude: None,
            velocity: None,
            rpm: None,
            tracking: None,
            last_imu_us: None,
            primed: false,
            u_lag: [0.0; MAX_MOTORS],
            gyro_a: Vector3::zeros(),
            force_a: Vector3::zeros(),
            u_a: [0.0; MAX_MOTORS],
            gyro_dot_b: Vector3::zeros(),
            force_b: Vector3::zeros(),
            u_b: [0.0; MAX_MOTORS],
        })
    }

    pub fn motor_count(&self) -> usize {
        self.m
    }

    /// Column i of B0 (motor i+1).
    pub fn b0_column(&self, i: usize) -> &[f64; 4] {
        &self.b0[i]
    }

    pub fn mass_kg(&self) -> f64 {
        self.mass_kg
    }

    /// Forgets all filter state and held samples (used after a reset).
    pub fn restart_filters(&mut self) {
        self.primed = false;
    }

    /// Takes one sample. Non-IMU samples are held (`Ok(None)`); an IMU sample yields a residual.
    pub fn push(&mut self, sample: &Sample) -> Result<Option<ResidualMeasurement>, Skip> {
        match sample {
            Sample::Imu(imu) => self.on_imu(imu).map(Some),
            Sample::Attitude(a) => {
                let q = a.body_to_ned.quaternion();
                if !q.coords.iter().all(|v| v.is_finite()) {
                    return Err(Skip::NonFinite(Stream::Attitude));
                }
                hold(
                    &mut self.attitude,
                    Stream::Attitude,
                    a.time_us,
                    a.body_to_ned,
                )
                .map(|_| None)
            }
            Sample::Velocity(v) => {
                if !v.velocity_ned_mps.iter().all(|x| x.is_finite()) {
                    return Err(Skip::NonFinite(Stream::Velocity));
                }
                hold(
                    &mut self.velocity,
                    Stream::Velocity,
                    v.time_us,
                    v.velocity_ned_mps,
                )
                .map(|_| None)
            }
            Sample::Motors(s) => {
                let mut u = [0.0; MAX_MOTORS];
                let mut pwm = [0.0; MAX_MOTORS];
                match &s.outputs {
                    MotorOutputs::PwmUs(p) => {
                        for i in 0..self.m {
                            pwm[i] = f64::from(p[i]);
                            u[i] = self.curve.thrust_fraction(pwm[i]);
                        }
                    }
                    MotorOutputs::ThrustFraction(f) => {
                        if !f[..self.m].iter().all(|v| v.is_finite()) {
                            return Err(Skip::NonFinite(Stream::Motors));
                        }
                        for i in 0..self.m {
                            u[i] = f[i].clamp(0.0, 1.0);
                        }
                    }
                }
                hold(&mut self.motors, Stream::Motors, s.time_us, (u, pwm)).map(|_| None)
            }
            Sample::Rpm(r) => {
                // A silent ESC reports NaN; any other non-finite or negative value is corrupt.
                if r.rpm[..self.m].iter().any(|v| v.is_infinite() || *v < 0.0) {
                    return Err(Skip::NonFinite(Stream::Rpm));
                }
                hold(&mut self.rpm, Stream::Rpm, r.time_us, r.rpm).map(|_| None)
            }
            Sample::TrackingError { time_us, s_ned } => {
                if !s_ned.iter().all(|v| v.is_finite()) {
                    return Err(Skip::NonFinite(Stream::TrackingError));
                }
                hold(&mut self.tracking, Stream::TrackingError, *time_us, *s_ned).map(|_| None)
            }
        }
    }

    fn on_imu(&mut self, imu: &ImuSample) -> Result<ResidualMeasurement, Skip> {
        if !(imu.specific_force_mps2.iter().all(|v| v.is_finite())
            && imu.gyro_rps.iter().all(|v| v.is_finite()))
        {
            return Err(Skip::NonFinite(Stream::Imu));
        }
        let t = imu.time_us;
        let previous = self.last_imu_us;
        if let Some(prev) = previous {
            if t <= prev {
                return Err(Skip::NonMonotonicTime {
                    stream: Stream::Imu,
                    time_us: t,
                    previous_us: prev,
                });
            }
        }
        self.last_imu_us = Some(t);

        let motors = fresh(&self.motors, Stream::Motors, t, self.cfg.motors_stale_ms);
        let attitude = fresh(
            &self.attitude,
            Stream::Attitude,
            t,
            self.cfg.attitude_stale_ms,
        );
        let velocity = fresh(
            &self.velocity,
            Stream::Velocity,
            t,
            self.cfg.velocity_stale_ms,
        );
        let (motors, attitude, velocity) = match (motors, attitude, velocity) {
            (Ok(m), Ok(a), Ok(v)) => (m, a, v),
            (Err(e), _, _) | (_, Err(e), _) | (_, _, Err(e)) => {
                // A hole in the inputs breaks the filters' history: start them again.
                self.primed = false;
                return Err(e);
            }
        };
        let (u_cmd, pwm) = motors;
        let limit_us = (self.cfg.imu_max_gap_ms * 1e3) as u64;
        let gap_us = previous.map(|p| t - p).unwrap_or(0);
        if !self.primed || gap_us > limit_us {
            let was_primed = self.primed;
            self.prime(imu, &u_cmd);
            return Err(if was_primed {
                Skip::ImuGap { gap_us, limit_us }
            } else {
                Skip::Warmup
            });
        }
        let dt = gap_us as f64 * 1e-6;

        // First-order motor lag, exact for a command held over dt.
        let k_lag = 1.0 - (-dt / self.tau_motor_s).exp();
        let ka = 1.0 - (-2.0 * std::f64::consts::PI * self.cfg.prefilter_hz * dt).exp();
        let kb = 1.0 - (-2.0 * std::f64::consts::PI * self.cfg.postfilter_hz * dt).exp();
        for i in 0..self.m {
            self.u_lag[i] += k_lag * (u_cmd[i] - self.u_lag[i]);
            self.u_a[i] += ka * (self.u_lag[i] - self.u_a[i]);
            self.u_b[i] += kb * (self.u_a[i] - self.u_b[i]);
        }
        let gyro_prev = self.gyro_a;
        self.gyro_a += ka * (imu.gyro_rps - self.gyro_a);
        self.force_a += ka * (imu.specific_force_mps2 - self.force_a);
        let gyro_dot = (self.gyro_a - gyro_prev) / dt;
        self.gyro_dot_b += kb * (gyro_dot - self.gyro_dot_b);
        self.force_b += kb * (self.force_a - self.force_b);

        let mut nominal = Vector4::zeros();
        for i in 0..self.m {
            for r in 0..4 {
                nominal[r] += self.b0[i][r] * self.u_b[i];
            }
        }
        let w = self.gyro_a;
        let moment = self.inertia * self.gyro_dot_b + w.cross(&(self.inertia * w));
        let measured = Vector4::new(-self.mass_kg * self.force_b.z, moment.x, moment.y, moment.z);
        let force_body_n = self.mass_kg * self.force_b + Vector3::new(0.0, 0.0, nominal[0]);
        let wrench = measured - nominal;
        if !(wrench.iter().all(|v| v.is_finite()) && force_body_n.iter().all(|v| v.is_finite())) {
            // Finite but absurd inputs overflowed: drop the poisoned filter history.
            self.primed = false;
            return Err(Skip::NonFinite(Stream::Imu));
        }

        let rpm = self
            .rpm
            .filter(|h| t.saturating_sub(h.time_us) as f64 <= self.cfg.rpm_stale_ms * 1e3)
            .map(|h| h.value);
        let tracking_error_ned = self
            .tracking
            .filter(|h| t.saturating_sub(h.time_us) as f64 <= self.cfg.velocity_stale_ms * 1e3)
            .map(|h| h.value);
        Ok(ResidualMeasurement {
            time_us: t,
            dt_s: dt,
            wrench,
            force_body_n,
            u_filtered: self.u_b,
            u_lagged: self.u_lag,
            u_command: u_cmd,
            pwm_us: pwm,
            body_to_ned: attitude,
            velocity_ned_mps: velocity,
            rpm,
            tracking_error_ned,
        })
    }

    /// Starts every filter at the current value, as if it had been steady.
    fn prime(&mut self, imu: &ImuSample, u_cmd: &[f64; MAX_MOTORS]) {
        self.u_lag = *u_cmd;
        self.u_a = *u_cmd;
        self.u_b = *u_cmd;
        self.gyro_a = imu.gyro_rps;
        self.force_a = imu.specific_force_mps2;
        self.force_b = imu.specific_force_mps2;
        self.gyro_dot_b = Vector3::zeros();
        self.primed = true;
    }
}

fn hold<T>(slot: &mut Option<Held<T>>, stream: Stream, time_us: u64, value: T) -> Result<(), Skip> {
    if let Some(h) = slot {
        if time_us < h.time_us {
            return Err(Skip::NonMonotonicTime {
                stream,
                time_us,
                previous_us: h.time_us,
            });
        }
    }
    *slot = Some(Held { time_us, value });
    Ok(())
}

fn fresh<T: Copy>(
    slot: &Option<Held<T>>,
    stream: Stream,
    now_us: u64,
    stale_ms: f64,
) -> Result<T, Skip> {
    let h = slot.as_ref().ok_or(Skip::Missing(stream))?;
    let age_us = now_us.saturating_sub(h.time_us);
    let limit_us = (stale_ms * 1e3) as u64;
    if age_us > limit_us {
        return Err(Skip::Stale {
            stream,
            age_us,
            limit_us,
        });
    }
    Ok(h.value)
}
