//! The NFFT combination (paper eq. 5): ĝ = B0(Ĥ − I)u + φâ.
//!
//! Each update splits the residual between the two models so that neither explains away the
//! other's part: η̂ is identified on y − φâ (with â from the previous step), then â is adapted
//! on y − B0(Ĥ − I)u (with the Ĥ just found). φ models forces only; the fault model's force
//! is its collective-thrust row along −z_body.

use std::path::Path;

use nalgebra::{Vector3, Vector4};
use thiserror::Error;

use super::basis::{Basis, BasisError, BasisInput, DragBasis, ForceFrame, MlpBasis};
use super::config::EstimatorConfig;
use super::detect::{self, Cusum, Detection, Innovation};
use super::effectiveness::{EffectivenessError, EffectivenessEstimator, Window};
use super::neural_fly::{CompositeAdaptation, MAX_H};
use super::onset::{OnsetHold, OnsetInput};
use super::residual::{ResidualMeasurement, ResidualMeter, Skip, VehicleError, VehicleParams};
use super::rotor_drag::{self, RotorDrag};
use super::rpm::{RpmCeiling, RpmModel};
use super::sample::Sample;
use super::thrust_row::ThrustRow;
use crate::model::MAX_MOTORS;

/// The wind's low-pass time constant, s. Unfiltered (20 ms), the gusts of ten minutes of
/// figure-8s at ω_f 20/s made 390 false updates; at 2 s, none (docs/estimator.md).
const WIND_FILTER_S: f64 = 2.0;

#[derive(Debug, Error)]
pub enum EstimatorError {
    #[error(transparent)]
    Vehicle(#[from] VehicleError),
    #[error(transparent)]
    Basis(#[from] BasisError),
    #[error("estimator config: {field}: {message}")]
    Config {
        field: &'static str,
        message: String,
    },
    #[error("basis has h = {0}; the filter takes 1..={MAX_H}")]
    BasisSize(usize),
}

/// Which part was reset because it went non-finite or its solver failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ResetCause {
    Effectiveness(EffectivenessError),
    Adaptation,
}

/// What happened to the sample just pushed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Status {
    /// An IMU sample produced a new estimate.
    Updated,
    /// A non-IMU sample was stored for the next update.
    Held,
    /// The sample was not used; the estimate is the previous one.
    Skipped(Skip),
    /// A part of the estimate went bad and was reset to its prior; the estimate shown is the
    /// reset one (all motors healthy and/or zero residual force), never the bad value.
    Reset(ResetCause),
}

/// The estimator's output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    pub time_us: u64,
    pub motor_count: usize,
    /// η̂ after eq. 24, index i = ArduPilot motor i+1: what the allocation uses (H = diag(η̂)).
    pub eta: [f64; MAX_MOTORS],
    /// η̂ from the optimiser, before eq. 24.
    pub eta_raw: [f64; MAX_MOTORS],
    /// φâ: predicted residual aerodynamic force, body frame, N.
    pub residual_force_body_n: Vector3<f64>,
    /// φâ in NED, N (the position feed-forward).
    pub residual_force_ned_n: Vector3<f64>,
    /// The residual wrench y of this update [thrust N, moments N·m].
    pub residual_wrench: Vector4<f64>,
    /// Body moments (roll, pitch, yaw; N·m) that the fault model B0(Ĥ − I)u leaves
    /// unexplained, low-passed: aerodynamic moments such as the asymmetric rotor drag of a
    /// vehicle with a dead motor in forward flight.
    pub moment_disturbance_nm: Vector3<f64>,
    /// Another set of motors explains the residual about as well as the suspected ones
    /// (`EffectivenessEstimator`'s ambiguity test): η̂ is not to be acted on until the
    /// vehicle's motion separates them (estimate/excitation.rs).
    pub ambiguous: bool,
    /// The ambiguity test's separation (+∞ when no motor is suspected).
    pub separation: f64,
    /// While ambiguous: the motors it cannot tell apart (bit i = motor i+1), else 0.
    pub candidates: u16,
    /// The named motors are in doubt: another set fits clearly better and the doubt is being
    /// timed before it turns the estimate ambiguous (`EffectivenessEstimator::doubting`). Not
    /// to be confirmed until it ends either way.
    pub doubted: bool,
    /// φâ and the thrust row's calibration are holding: an onset, or an identification not
    /// yet settled (estimate/onset.rs).
    pub onset_hold: bool,
    /// This update's prediction error on the rows the onset hold watches [thrust, roll, pitch]:
    /// the residual against the model with the last update's η̂, in σ of the rows'
    /// healthy-flight noise (NaN until it is measured). The detection stage's input.
    pub innovation: Innovation,
    /// The detection stage's verdict (estimate/detect.rs). Its alarm restarts the ℓ1 sums
    /// (estimate/effectiveness.rs `Window`) and lets the bridge confirm a deep crossing sooner
    /// (run/events.rs `DEFAULT_FAST_CONFIRM_MS`).
    pub detection: Detection,
    /// The young-sums test holds at this update (below `SLOW_AIRSPEED_MPS`,
    /// estimate/effectiveness.rs): a fast confirmation then waits long enough for its doubt
    /// (run/events.rs `DEFAULT_FAST_CONFIRM_MS`, otherwise `DEFAULT_FAST_CONFIRM_AT_SPEED_MS`).
    pub young_test: bool,
    pub status: Status,
}

impl Estimate {
    fn healthy(time_us: u64, m: usize) -> Self {
        Estimate {
            time_us,
            motor_count: m,
            eta: [1.0; MAX_MOTORS],
            eta_raw: [1.0; MAX_MOTORS],
            residual_force_body_n: Vector3::zeros(),
            residual_force_ned_n: Vector3::zeros(),
            residual_wrench: Vector4::zeros(),
            moment_disturbance_nm: Vector3::zeros(),
            ambiguous: false,
            separation: f64::INFINITY,
            candidates: 0,
            doubted: false,
            onset_hold: false,
            innovation: [f64::NAN; detect::ROWS],
            detection: Detection::default(),
            young_test: true,
            status: Status::Held,
        }
    }

    /// Motors whose η̂ is below ξ (shaped to 0), as a bit mask (bit i = motor i+1).
    pub fn failed_mask(&self) -> u16 {
        (0..self.motor_count)
            .filter(|&i| self.eta[i] <= 0.0)
            .fold(0, |m, i| m | (1 << i))
    }

    /// Motors at or above ζ (shaped to 1).
    pub fn healthy_mask(&self) -> u16 {
        (0..self.motor_count)
            .filter(|&i| self.eta[i] >= 1.0)
            .fold(0, |m, i| m | (1 << i))
    }
}

/// Counts of what the estimator did, for telemetry and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    pub updates: u64,
    pub skipped: u64,
    pub resets: u64,
}

pub struct Estimator {
    residual: ResidualMeter,
    effectiveness: EffectivenessEstimator,
    rpm: RpmModel,
    adaptation: CompositeAdaptation,
    basis: Box<dyn Basis>,
    phi: [f64; MAX_H],
    last: Estimate,
    /// The residual of the last update: `nfft train` takes its labels from here, so training
    /// and flight measure the residual with the same code.
    last_measurement: Option<ResidualMeasurement>,
    counters: Counters,
    moment_filter_s: f64,
    /// The last update's rpm ceilings (none without fresh ESC telemetry or with rpm off).
    last_rpm: RpmCeiling,
    thrust_row: ThrustRow,
    onset: OnsetHold,
    detector: Cusum,
    /// What the thrust row decides with: its noise weight and `decisive_ratio`.
    decisive_ratio: f64,
    rotor_drag: RotorDrag,
    drag_columns: [[f64; 4]; MAX_MOTORS],
    /// The horizontal wind the rotor drag columns fly in, low-passed (estimate/rotor_drag.rs).
    wind_ned: Vector3<f64>,
}

impl Estimator {
    /// φ from `cfg.neural_fly.weights_file` when set, else the analytic drag basis.
    pub fn new(vehicle: VehicleParams, cfg: EstimatorConfig) -> Result<Self, EstimatorError> {
        let basis: Box<dyn Basis> = if cfg.neural_fly.weights_file.is_empty() {
            Box::new(DragBasis {
                linear_n_per_mps: cfg.neural_fly.drag_linear_n_per_mps,
                quadratic_n_per_mps2: cfg.neural_fly.drag_quadratic_n_per_mps2,
            })
        } else {
            Box::new(MlpBasis::load(
                Path::new(&cfg.neural_fly.weights_file),
                vehicle.motor_count(),
            )?)
        };
        Self::with_basis(vehicle, cfg, basis)
    }

    pub fn with_basis(
        vehicle: VehicleParams,
        cfg: EstimatorConfig,
        basis: Box<dyn Basis>,
    ) -> Result<Self, EstimatorError> {
        cfg.validate()
            .map_err(|(field, message)| EstimatorError::Config { field, message })?;
        let h = basis.h();
        if h == 0 || h > MAX_H {
            return Err(EstimatorError::BasisSize(h));
        }
        let esc_rpm = vehicle.esc_rpm;
        let rotor_drag = if cfg.effectiveness.rotor_drag {
            vehicle.rotor_drag.clone()
        } else {
            RotorDrag::none()
        };
        let residual = ResidualMeter::new(vehicle, cfg.residual.clone())?;
        let m = residual.motor_count();
        let cols: Vec<[f64; 4]> = (0..m).map(|i| *residual.b0_column(i)).collect();
        let lift_n: f64 = cols.iter().map(|c| c[0]).sum();
        let hover_u = residual.mass_kg() * crate::model::vehicle::GRAVITY_MSS / lift_n;
        let mut adaptation = CompositeAdaptation::new(&cfg.neural_fly, h);
        if let Some(prior) = basis.prior() {
            adaptation.set_prior(&prior);
        }
        let moment_filter_s = cfg.residual.moment_filter_s;
        Ok(Estimator {
            moment_filter_s,
            thrust_row: ThrustRow::new(cfg.thrust_row.clone(), lift_n * hover_u),
            onset: OnsetHold::new(cfg.thrust_row.clone()),
            detector: Cusum::new(&cfg.detection),
            decisive_ratio: cfg.thrust_row.decisive_ratio,
            effectiveness: EffectivenessEstimator::new(cfg.effectiveness.clone(), &cols, hover_u),
            rpm: RpmModel::new(cfg.rpm.clone(), esc_rpm, m),
            last_rpm: RpmCeiling::none(),
            adaptation,
            basis,
            phi: [0.0; MAX_H],
            last: Estimate::healthy(0, m),
            last_measurement: None,
            counters: Counters::default(),
            residual,
            rotor_drag,
            drag_columns: [[0.0; 4]; MAX_MOTORS],
            wind_ned: Vector3::zeros(),
        })
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    pub fn last(&self) -> &Estimate {
        &self.last
    }

    /// The residual measurement behind the last `Updated` estimate.
    pub fn last_measurement(&self) -> Option<&ResidualMeasurement> {
        self.last_measurement.as_ref()
    }

    pub fn effectiveness(&self) -> &EffectivenessEstimator {
        &self.effectiveness
    }

    /// What ESC rpm said at the last update: each motor's thrust fraction kept and the ceiling
    /// on its η̂ (NaN / +∞ where it said nothing).
    pub fn last_rpm(&self) -> &RpmCeiling {
        &self.last_rpm
    }

    pub fn adaptation(&self) -> &CompositeAdaptation {
        &self.adaptation
    }

    /// The thrust row's calibration and measured noise.
    pub fn thrust_row(&self) -> &ThrustRow {
        &self.thrust_row
    }

    /// Takes one sample of any stream. IMU samples run a full update (η̂ + â + φ).
    pub fn update(&mut self, sample: &Sample) -> Estimate {
        let z = match self.residual.push(sample) {
            Ok(Some(z)) => z,
            Ok(None) => {
                self.last.status = Status::Held;
                return self.last;
            }
            Err(skip) => {
                self.counters.skipped += 1;
                self.last.status = Status::Skipped(skip);
                return self.last;
            }
        };
        self.last_measurement = Some(z);
        let m = self.residual.motor_count();
        let mut est = self.last;
        est.time_us = z.time_us;
        est.residual_wrench = z.wrench;
        est.status = Status::Updated;

        // φ(x) and the aerodynamic force it predicts with the current â, in the body frame.
        let x = BasisInput {
            velocity_ned_mps: z.velocity_ned_mps,
            body_to_ned: z.body_to_ned,
            motor_count: m,
            thrust_fraction: z.u_lagged,
            pwm_us: z.pwm_us,
        };
        let h = self.adaptation.h();
        self.basis.eval(&x, &mut self.phi[..h]);
        let to_body = |v: Vector3<f64>, frame: ForceFrame| match frame {
            ForceFrame::Body => v,
            ForceFrame::Ned => z.body_to_ned.inverse_transform_vector(&v),
        };
        let frame = self.basis.frame();
        let aero_body = to_body(self.adaptation.predict(&self.phi[..h]), frame);

        // The thrust row as calibrated in healthy flight (thrust_row.rs): B0 predicts
        // `collective_n`, the vehicle makes `scale` times that.
        let scale = self.thrust_row.scale();
        let collective_n: f64 = (0..m)
            .map(|i| self.residual.b0_column(i)[0] * z.u_filtered[i])
            .sum();
        let calibration_n = (scale - 1.0) * collective_n;
        self.effectiveness.set_thrust_scale(scale);
        if !self.rotor_drag.is_none() {
            let mut thrust_n = [0.0; MAX_MOTORS];
            for i in 0..m {
                thrust_n[i] = self.residual.b0_column(i)[0] * scale * z.u_filtered[i];
            }
            // The wind, low-passed: the drag force that gives it is noisy and moves with each
            // gust, while the wind the rotors fly in changes slowly. Held through a failure's
            // identification, like everything else that learns in healthy flight.
            if !self.onset.holding() {
                let mut making_n = thrust_n;
                for i in 0..m {
                    making_n[i] *= self.last.eta_raw[i].clamp(0.0, 1.0);
                }
                if let Some(w) = self.rotor_drag.wind_ned(
                    &z.force_body_n,
                    &making_n,
                    &z.body_to_ned,
                    &z.velocity_ned_mps,
                ) {
                    let alpha = 1.0 - (-z.dt_s.max(0.0) / WIND_FILTER_S).exp();
                    self.wind_ned += (w - self.wind_ned) * alpha;
                }
            }
            let v_air = z
                .body_to_ned
                .inverse_transform_vector(&(z.velocity_ned_mps - self.wind_ned));
            self.effectiveness.set_airspeed(v_air.norm());
            self.rotor_drag
                .columns(&v_air, &z.u_filtered, &thrust_n, &mut self.drag_columns);
            let mut fault = self.drag_columns;
            rotor_drag::fade_low_commands(&mut fault, &z.u_filtered);
            self.effectiveness.set_rotor_drag(&fault);
        }
        let row_weights = self.effectiveness.config().row_weights;
        self.effectiveness.set_selection_weight(
            self.thrust_row.selection_weight(&row_weights),
            self.decisive_ratio,
        );
        self.effectiveness.set_identifying(self.onset.holding());
        // η̂ on y − φâ: the aerodynamic force's −z component is a thrust residual.
        let mut y_eta = z.wrench - Vector4::new(-aero_body.z + calibration_n, 0.0, 0.0, 0.0);
        // The healthy rotors' drag moments move with their commands, which the controller
        // spreads unevenly after a failure; what they make at these commands is not a loss.
        // (Their drag along z is in φâ already.)
        for i in 0..m {
            for r in 1..4 {
                y_eta[r] -= self.drag_columns[i][r] * z.u_filtered[i];
            }
        }
        // The rpm calibration holds still while any motor is in doubt (estimate/rpm.rs).
        let zeta = self.effectiveness.config().zeta;
        let suspected = self.last.eta_raw[..m].iter().any(|&e| e < zeta);
        let rpm = z.rpm.and_then(|r| {
            self.rpm
                .ceiling(z.dt_s, &r, &z.u_lagged, &z.u_command, suspected)
        });
        self.last_rpm = rpm.unwrap_or_else(RpmCeiling::none);
        // The detection stage, on the fault model as the last update left it: its prediction
        // error must not shrink as this update's η̂ starts to explain a failure. Its alarm
        // restarts the identification on the samples since its statistics left zero.
        let mut prior = y_eta;
        for i in 0..m {
            let c = fault_column(&self.residual, i, scale);
            let k = (self.last.eta_raw[i] - 1.0) * z.u_filtered[i];
            for r in 0..4 {
                prior[r] -= c[r] * k;
            }
        }
        est.innovation =
            detect::innovation([prior[0], prior[1], prior[2]], self.thrust_row.noise());
        est.detection = self.detector.update(z.dt_s, &est.innovation);
        self.effectiveness.set_window(
            if est.detection.alarm && !self.last.detection.alarm && !suspected {
                Window::Restart
            } else if self.detector.quiet() {
                Window::Quiet
            } else {
                Window::Open
            },
        );
        match self
            .effectiveness
            .update(z.dt_s, &y_eta, &z.u_filtered, rpm.as_ref())
        {
            Ok(eta) => {
                est.eta = eta.shaped;
                est.eta_raw = eta.raw;
                est.ambiguous = eta.ambiguous;
                est.separation = eta.separation;
                est.candidates = eta.candidates;
                est.doubted = self.effectiveness.doubting() && !eta.ambiguous;
                est.young_test = self.effectiveness.young_test_holds();
            }
            Err(e) => {
                self.effectiveness.reset();
                self.residual.restart_filters();
                self.counters.resets += 1;
                est.eta = [1.0; MAX_MOTORS];
                est.eta_raw = [1.0; MAX_MOTORS];
                est.moment_disturbance_nm = Vector3::zeros();
                est.ambiguous = false;
                est.separation = f64::INFINITY;
                est.candidates = 0;
                est.doubted = false;
                self.onset.reset();
                self.detector.reset();
                est.status = Status::Reset(ResetCause::Effectiveness(e));
            }
        }

        // â on y − B0(Ĥ − I)u: remove the fault model's thrust deficit from the force residual.
        let column = |i: usize| fault_column(&self.residual, i, scale);
        let mut fault = Vector4::<f64>::zeros();
        let mut fault_raw = Vector4::<f64>::zeros();
        for i in 0..m {
            let c = column(i);
            let k = (est.eta[i] - 1.0) * z.u_filtered[i];
            let k_raw = (est.eta_raw[i] - 1.0) * z.u_filtered[i];
            for r in 0..4 {
                fault[r] += c[r] * k;
                fault_raw[r] += c[r] * k_raw;
            }
        }
        // The thrust â is adapted against is the physical deficit, the raw η̂ of the motors in
        // doubt: eq. 24's shaping reads a motor at 0.48 as 0.1, and the deficit it overstates
        // would be learnt by â as lift, which then reads as more lost thrust in y_η (a feedback
        // that settled two motors at 48 % near 0.2 on SITL).
        let zeta = self.effectiveness.config().zeta;
        let fault_thrust: f64 = (0..m)
            .map(|i| {
                let raw = est.eta_raw[i];
                let eta = if raw < zeta { raw } else { 1.0 };
                column(i)[0] * (eta - 1.0) * z.u_filtered[i]
            })
            .sum();
        // The same fault model's moments; what it leaves over, low-passed (exact first order).
        let unexplained = Vector3::new(
            z.wrench[1] - fault[1],
            z.wrench[2] - fault[2],
            z.wrench[3] - fault[3],
        );
        if unexplained.iter().all(|v| v.is_finite()) {
            let alpha = 1.0 - (-z.dt_s.max(0.0) / self.moment_filter_s).exp();
            est.moment_disturbance_nm += (unexplained - est.moment_disturbance_nm) * alpha;
        }
        // From the first unexplained moment until the identification settles, nothing that
        // adapts in healthy flight learns (onset.rs): φâ would learn the thrust deficit as lift.
        let suspects = (0..m)
            .filter(|&i| est.eta_raw[i] < zeta)
            .fold(0u16, |b, i| b | (1 << i));
        let doubt_below = self.effectiveness.config().debias_candidate;
        let doubt = est.eta_raw[..m].iter().any(|&e| e < doubt_below);
        let was_holding = self.onset.holding();
        let thrust_left_n = y_eta[0] - fault_raw[0];
        let noise = self.thrust_row.noise();
        est.onset_hold = self.onset.update(&OnsetInput {
            dt_s: z.dt_s,
            unexplained_nm: unexplained,
            thrust_left_n,
            noise,
            suspects,
            doubt,
            ambiguous: est.ambiguous,
            doubting: self.effectiveness.doubting(),
        });
        // An onset from healthy flight: the data before it fits every explanation of the
        // failure alike badly. A hold that resumes because the suspects changed keeps them.
        let was_healthy = !self.last.eta_raw[..m].iter().any(|&e| e < doubt_below);
        if est.onset_hold && !was_holding && was_healthy {
            self.effectiveness.restart_verdict();
        }
        if !est.onset_hold && suspects == 0 && !doubt && !est.ambiguous {
            self.thrust_row
                .learn(z.dt_s, &(y_eta - fault_raw), collective_n);
        }
        let y_a_body = z.force_body_n + Vector3::new(0.0, 0.0, fault_thrust + calibration_n);
        let s_ned = z.tracking_error_ned.unwrap_or_else(Vector3::zeros);
        let (y_a, s) = match frame {
            ForceFrame::Body => (y_a_body, z.body_to_ned.inverse_transform_vector(&s_ned)),
            ForceFrame::Ned => (z.body_to_ned.transform_vector(&y_a_body), s_ned),
        };
        // While the identification is ambiguous, â holds too: the thrust row is then the
        // evidence that separates the explanations, and â adapting on it would learn whichever
        // one the estimate leans to as aerodynamic lift (SITL hover-m4m7-half: 2+6 named).
        let predicted = if est.onset_hold {
            self.adaptation.predict(&self.phi[..h])
        } else {
            self.adaptation.update(z.dt_s, &self.phi[..h], &y_a, &s)
        };
        if self.adaptation.is_finite() && predicted.iter().all(|v| v.is_finite()) {
            let body = to_body(predicted, frame);
            est.residual_force_body_n = body;
            est.residual_force_ned_n = z.body_to_ned.transform_vector(&body);
        } else {
            self.adaptation.reset();
            self.residual.restart_filters();
            self.counters.resets += 1;
            est.residual_force_body_n = Vector3::zeros();
            est.residual_force_ned_n = Vector3::zeros();
            est.status = Status::Reset(ResetCause::Adaptation);
        }
        self.counters.updates += 1;
        self.last = est;
        est
    }
}

/// Motor i's column of B0 with the thrust row calibrated by `scale`: the fault model's, for the
/// detection stage's prior and for â.
fn fault_column(residual: &ResidualMeter, i: usize, scale: f64) -> [f64; 4] {
    let mut c = *residual.b0_column(i);
    c[0] *= scale;
    c
}
