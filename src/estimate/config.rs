//! Estimator tuning, loaded from a TOML file (params/estimator.toml).
//!
//! Every field has a default that works on the shipped octocopter, so a file only lists what
//! it changes. Errors name the file, the line and the field.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::model::toml_spans::{line_of, line_of_field};

#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}:{line}: {message}")]
    Parse {
        file: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{file}:{line}: field `{field}`: {message}")]
    Invalid {
        file: PathBuf,
        line: usize,
        field: &'static str,
        message: String,
    },
}

/// Which solver identifies η̂ (paper §III-A).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EffectivenessMethod {
    /// Eq. 23 solved exactly on each update (box-constrained active set).
    L1Exact,
    /// The recursive law of eq. 13 and 15, integrated in time.
    Continuous,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ResidualConfig {
    /// Cut-off of the low-pass stage applied before differentiating the gyro (and, to keep the
    /// channels aligned, to specific force and the motor commands too), Hz.
    pub prefilter_hz: f64,
    /// Cut-off of the second stage, after differentiation, applied to every channel, Hz.
    pub postfilter_hz: f64,
    /// An IMU gap longer than this resets the filters, ms.
    pub imu_max_gap_ms: f64,
    pub motors_stale_ms: f64,
    pub attitude_stale_ms: f64,
    pub velocity_stale_ms: f64,
    pub rpm_stale_ms: f64,
    /// Time constant of the low-passed moment residual the fault model leaves unexplained
    /// (`Estimate::moment_disturbance_nm`), s: the allocation trims it out of the mixer.
    pub moment_filter_s: f64,
}

impl Default for ResidualConfig {
    fn default() -> Self {
        ResidualConfig {
            prefilter_hz: 20.0,
            postfilter_hz: 20.0,
            imu_max_gap_ms: 50.0,
            motors_stale_ms: 100.0,
            attitude_stale_ms: 100.0,
            velocity_stale_ms: 250.0,
            rpm_stale_ms: 250.0,
            moment_filter_s: 0.1,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EffectivenessConfig {
    pub method: EffectivenessMethod,
    /// ω_f of eq. 23, 1/s.
    pub forgetting_rate_per_s: f64,
    /// γ of eq. 23, relative to the mean diagonal of its time-weighted sums in steady hover
    /// (u_hover²·mean_i (B0ᵀWB0)_ii / ω_f), so that it does not depend on the vehicle's size.
    pub l1_weight: f64,
    /// Weights of the four residual rows [thrust, roll, pitch, yaw] in the least squares.
    pub row_weights: [f64; 4],
    /// ζ of eq. 24: at or above, a motor counts as healthy.
    pub zeta: f64,
    /// ξ of eq. 24: below, a motor counts as failed.
    pub xi: f64,
    /// Relative Tikhonov term that makes the QP strictly convex (see docs/estimator.md).
    pub ridge: f64,
    /// γ of eq. 13 and 15 (continuous law only; its G term weighs differently from eq. 23's).
    pub continuous_l1_weight: f64,
    /// ε of the smoothed ℓ1 norm (continuous law only).
    pub epsilon: f64,
    /// Initial P_η of the continuous law, times identity.
    pub p0: f64,
    /// The identification turns ambiguous when its separation (`EtaEstimate::separation`)
    /// falls below half of this, and unambiguous again above it. While ambiguous the
    /// allocation does not act on it and the bridge excites the vehicle to resolve it.
    pub ambiguity_separation: f64,
    /// A motor below ξ this long has an established failure, s ...
    pub established_after_s: f64,
    /// ... and its ℓ1 weight is multiplied by this (reweighted ℓ1; 1 turns it off).
    pub established_l1_factor: f64,
    /// A motor whose ℓ1 η̂ stays below this for `debias_after_s` is re-estimated without the
    /// ℓ1 term (debiasing), as a motor below ζ is at once.
    pub debias_candidate: f64,
    pub debias_after_s: f64,
    /// The fault model's columns carry each rotor's drag (estimate/rotor_drag.rs), from the
    /// vehicle file's `rotor_drag_k`; false: B0's columns alone, as eq. 7 has them.
    pub rotor_drag: bool,
}

impl Default for EffectivenessConfig {
    fn default() -> Self {
        EffectivenessConfig {
            method: EffectivenessMethod::L1Exact,
            forgetting_rate_per_s: 5.0,
            l1_weight: 0.34,
            row_weights: [0.15, 4.0, 4.0, 40.0],
            zeta: 0.75,
            xi: 0.45,
            ridge: 1e-6,
            continuous_l1_weight: 0.1,
            epsilon: 1e-2,
            p0: 0.05,
            ambiguity_separation: 0.25,
            established_after_s: 0.3,
            established_l1_factor: 0.3,
            debias_candidate: 0.9,
            debias_after_s: 0.2,
            rotor_drag: true,
        }
    }
}

/// ESC rpm as a thrust measurement (estimate/rpm.rs). The law that links rpm to thrust, and the
/// rpm at full command, are the vehicle file's (`[esc_rpm]`): they describe the hardware.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RpmConfig {
    /// Use ESC telemetry when it comes (`nfft run --no-rpm`, `nfft replay --no-rpm` turn it off).
    pub enabled: bool,
    /// η̂_i ≤ (the thrust fraction rpm_i allows) + this: rpm noise, telemetry a period old, and
    /// a law that is only approximately the rotor's.
    pub margin: f64,
    /// Below this thrust command a motor's rpm says nothing.
    pub min_thrust_fraction: f64,
    /// Time constant of the online rpm calibration when the vehicle file gives no rpm scale, s.
    pub calibration_time_s: f64,
    /// The expected rpm follows a rising command with this lag, s (ESC telemetry comes at
    /// ~50 Hz; a falling command is followed at once).
    pub command_rise_s: f64,
}

impl Default for RpmConfig {
    fn default() -> Self {
        RpmConfig {
            enabled: true,
            margin: 0.03,
            min_thrust_fraction: 0.05,
            calibration_time_s: 5.0,
            command_rise_s: 0.03,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NeuralFlyConfig {
    /// λ of eq. 26–27, 1/s.
    pub lambda_per_s: f64,
    /// R of eq. 26–27, the noise intensity of each force axis, N²·s.
    pub r: f64,
    /// Q of eq. 27, times identity, per second.
    pub q: f64,
    /// P_a(0), times identity; Theorem 3 needs p0 ≤ q / (2λ).
    pub p0: f64,
    /// Trained φ (safetensors, see docs/estimator.md), relative to this file. Empty: the
    /// analytic drag basis.
    pub weights_file: String,
    /// Prior drag of the analytic basis: linear coefficient per body axis, N/(m/s).
    pub drag_linear_n_per_mps: [f64; 3],
    /// Prior drag of the analytic basis: quadratic coefficient per body axis, N/(m/s)².
    pub drag_quadratic_n_per_mps2: [f64; 3],
}

impl Default for NeuralFlyConfig {
    fn default() -> Self {
        NeuralFlyConfig {
            lambda_per_s: 0.1,
            r: 2.0,
            q: 1.0,
            p0: 1.0,
            weights_file: String::new(),
            drag_linear_n_per_mps: [0.0; 3],
            drag_quadratic_n_per_mps2: [0.0; 3],
        }
    }
}

/// The thrust row's calibration and noise (estimate/thrust_row.rs), and the onset hold that
/// keeps them, and â, from learning a failure (estimate/onset.rs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ThrustRowConfig {
    /// false: the thrust row keeps its fixed `effectiveness.row_weights` entry everywhere, the
    /// collective is not calibrated and nothing is held at an onset (the estimator as before).
    pub enabled: bool,
    /// Time constant of the collective-thrust calibration, learnt in healthy flight only, s.
    pub calibration_time_s: f64,
    /// Window of the residual rows' mean square in healthy flight (their measured noise), s.
    pub noise_time_s: f64,
    /// The thrust row decides between two explanations when one's noise-weighted misfit
    /// exceeds the other's by this factor.
    pub decisive_ratio: f64,
    /// An unexplained roll or pitch moment beyond this many of its healthy-flight σ is an
    /// onset: â and the calibration hold.
    pub onset_sigma: f64,
    /// ... for at most this long if no motor becomes a suspect (a manoeuvre), s.
    pub onset_max_s: f64,
    /// The hold ends once the suspected motors have stood unchanged and unambiguous this long, s.
    pub settle_s: f64,
}

impl Default for ThrustRowConfig {
    fn default() -> Self {
        ThrustRowConfig {
            enabled: true,
            calibration_time_s: 5.0,
            noise_time_s: 2.0,
            decisive_ratio: 2.0,
            onset_sigma: 6.0,
            onset_max_s: 0.5,
            settle_s: 0.3,
        }
    }
}

/// The detection stage's sequential test (estimate/detect.rs), in units of each row's
/// healthy-flight σ as the thrust row measures it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectionConfig {
    /// The excursion healthy flight makes routinely: only the part of |z| above it counts, σ.
    pub drift_sigma: f64,
    /// The alarm threshold on the integrated excess, σ·s.
    pub threshold_sigma_s: f64,
}

impl Default for DetectionConfig {
    fn default() -> Self {
        DetectionConfig {
            drift_sigma: 8.0,
            threshold_sigma_s: 0.5,
        }
    }
}

/// The excitation that resolves an ambiguous identification (estimate/excitation.rs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExcitationConfig {
    pub enabled: bool,
    /// Horizontal acceleration added to the feed-forward, m/s² (tilt ≈ amplitude/g).
    pub amplitude_mps2: f64,
    /// Turns per second of its direction.
    pub frequency_hz: f64,
    /// Ramp in, s.
    pub ramp_s: f64,
    /// Kept up (fading) this long after the last ambiguous update, s.
    pub hold_s: f64,
    /// Longest excitation for one ambiguity, s; after it the mixer stays nominal.
    pub max_s: f64,
}

impl Default for ExcitationConfig {
    fn default() -> Self {
        ExcitationConfig {
            enabled: true,
            amplitude_mps2: 1.0,
            frequency_hz: 2.0,
            ramp_s: 0.2,
            hold_s: 0.5,
            max_s: 6.0,
        }
    }
}

/// The largest excitation accepted: ArduCopter's feed-forward is a position-controller input,
/// and 3 m/s² (17° of tilt) is already a manoeuvre, not a probe.
pub const MAX_EXCITATION_MPS2: f64 = 3.0;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    pub residual: ResidualConfig,
    pub effectiveness: EffectivenessConfig,
    pub rpm: RpmConfig,
    pub thrust_row: ThrustRowConfig,
    pub detection: DetectionConfig,
    pub neural_fly: NeuralFlyConfig,
    pub excitation: ExcitationConfig,
    pub on_uncontrollable: OnUncontrollableConfig,
}

/// What the bridge does when a confirmed failure cannot be flown (run/uncontrollable.rs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OnUncontrollableConfig {
    /// "none" (report only), "land" or "parachute".
    pub action: crate::run::uncontrollable::UncontrollableAction,
    /// The refused allocation and the identification must both hold this long first, s.
    pub confirm_s: f64,
}

impl Default for OnUncontrollableConfig {
    fn default() -> Self {
        OnUncontrollableConfig {
            action: crate::run::uncontrollable::UncontrollableAction::None,
            confirm_s: 0.05,
        }
    }
}

/// The longest confirmation accepted: the issue asks for the action within 0.3 s of the
/// failure, and identification alone takes about 0.13 s.
pub const MAX_UNCONTROLLABLE_CONFIRM_S: f64 = 0.15;

impl EstimatorConfig {
    /// Fills an unset (all-zero) drag prior of the analytic basis from the vehicle file's aero
    /// model: rotor drag k·√T_hover per rotor summed over the rotors (linear), and ½ρ·areaCd
    /// (quadratic), the same laws the simulator and ArduPilot SITL use (SIM_Motor.cpp,
    /// SIM_Frame.cpp).
    pub fn with_vehicle_drag_prior(mut self, vehicle: &crate::model::Vehicle) -> Self {
        let n = &mut self.neural_fly;
        if n.drag_linear_n_per_mps == [0.0; 3] && n.drag_quadratic_n_per_mps2 == [0.0; 3] {
            let aero = &vehicle.aero;
            let hover_n = vehicle.mass_kg() * crate::model::vehicle::GRAVITY_MSS
                / vehicle.motor_count().max(1) as f64;
            let linear = aero.rotor_drag_k * hover_n.sqrt() * vehicle.motor_count() as f64;
            let quadratic = 0.5 * aero.air_density_kg_m3 * aero.body_drag_area_m2;
            n.drag_linear_n_per_mps = [linear; 3];
            n.drag_quadratic_n_per_mps2 = [quadratic; 3];
        }
        self
    }

    /// Reads and validates `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        let mut cfg = Self::parse(&text, path)?;
        if !cfg.neural_fly.weights_file.is_empty() {
            let base = path.parent().unwrap_or(Path::new("."));
            cfg.neural_fly.weights_file = base
                .join(&cfg.neural_fly.weights_file)
                .to_string_lossy()
                .into_owned();
        }
        Ok(cfg)
    }

    /// Parses and validates TOML `text`; `file` only names the source in errors.
    pub fn parse(text: &str, file: &Path) -> Result<Self, ConfigError> {
        let cfg: EstimatorConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_path_buf(),
            line: e.span().map(|s| line_of(text, s.start)).unwrap_or(0),
            message: e.message().to_string(),
        })?;
        if let Err((field, message)) = cfg.validate() {
            return Err(ConfigError::Invalid {
                file: file.to_path_buf(),
                line: line_of_field(text, field),
                field,
                message,
            });
        }
        Ok(cfg)
    }

    /// Checks ranges; the error is (field, what was expected and what came).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        fn positive(field: &'static str, v: f64) -> Result<(), (&'static str, String)> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((field, format!("expected a finite number > 0, got {v}")))
            }
        }
        fn non_negative(field: &'static str, v: f64) -> Result<(), (&'static str, String)> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err((field, format!("expected a finite number >= 0, got {v}")))
            }
        }
        let c = self.on_uncontrollable.confirm_s;
        if !(c.is_finite() && (0.0..=MAX_UNCONTROLLABLE_CONFIRM_S).contains(&c)) {
            return Err((
                "on_uncontrollable.confirm_s",
                format!("expected 0..={MAX_UNCONTROLLABLE_CONFIRM_S} s, got {c}"),
            ));
        }
        let r = &self.residual;
        positive("residual.prefilter_hz", r.prefilter_hz)?;
        positive("residual.postfilter_hz", r.postfilter_hz)?;
        positive("residual.imu_max_gap_ms", r.imu_max_gap_ms)?;
        positive("residual.motors_stale_ms", r.motors_stale_ms)?;
        positive("residual.attitude_stale_ms", r.attitude_stale_ms)?;
        positive("residual.velocity_stale_ms", r.velocity_stale_ms)?;
        positive("residual.rpm_stale_ms", r.rpm_stale_ms)?;
        positive("residual.moment_filter_s", r.moment_filter_s)?;
        let e = &self.effectiveness;
        positive(
            "effectiveness.forgetting_rate_per_s",
            e.forgetting_rate_per_s,
        )?;
        non_negative("effectiveness.l1_weight", e.l1_weight)?;
        for w in e.row_weights {
            non_negative("effectiveness.row_weights", w)?;
        }
        if !(0.0..=1.0).contains(&e.zeta) || !(0.0..=1.0).contains(&e.xi) || e.zeta <= e.xi {
            return Err((
                "effectiveness.zeta",
                format!(
                    "expected 0 <= xi < zeta <= 1, got xi {} and zeta {}",
                    e.xi, e.zeta
                ),
            ));
        }
        positive("effectiveness.ridge", e.ridge)?;
        non_negative("effectiveness.continuous_l1_weight", e.continuous_l1_weight)?;
        positive("effectiveness.epsilon", e.epsilon)?;
        positive("effectiveness.p0", e.p0)?;
        non_negative("effectiveness.ambiguity_separation", e.ambiguity_separation)?;
        non_negative("effectiveness.established_after_s", e.established_after_s)?;
        if !(e.debias_candidate >= e.zeta && e.debias_candidate <= 1.0) {
            return Err((
                "effectiveness.debias_candidate",
                format!(
                    "expected zeta ({}) <= debias_candidate <= 1, got {}",
                    e.zeta, e.debias_candidate
                ),
            ));
        }
        non_negative("effectiveness.debias_after_s", e.debias_after_s)?;
        if !(e.established_l1_factor > 0.0 && e.established_l1_factor <= 1.0) {
            return Err((
                "effectiveness.established_l1_factor",
                format!(
                    "expected a number in (0, 1], got {}",
                    e.established_l1_factor
                ),
            ));
        }
        let p = &self.rpm;
        if !(p.margin.is_finite() && (0.0..1.0).contains(&p.margin)) {
            return Err((
                "rpm.margin",
                format!("expected a number in [0, 1), got {}", p.margin),
            ));
        }
        non_negative("rpm.min_thrust_fraction", p.min_thrust_fraction)?;
        positive("rpm.calibration_time_s", p.calibration_time_s)?;
        positive("rpm.command_rise_s", p.command_rise_s)?;
        let n = &self.neural_fly;
        let t = &self.thrust_row;
        positive("thrust_row.calibration_time_s", t.calibration_time_s)?;
        positive("thrust_row.noise_time_s", t.noise_time_s)?;
        if !(t.decisive_ratio.is_finite() && t.decisive_ratio >= 1.0) {
            return Err((
                "thrust_row.decisive_ratio",
                format!("expected a finite number >= 1, got {}", t.decisive_ratio),
            ));
        }
        positive("thrust_row.onset_sigma", t.onset_sigma)?;
        non_negative("thrust_row.onset_max_s", t.onset_max_s)?;
        non_negative("thrust_row.settle_s", t.settle_s)?;
        positive("detection.drift_sigma", self.detection.drift_sigma)?;
        positive(
            "detection.threshold_sigma_s",
            self.detection.threshold_sigma_s,
        )?;
        positive("neural_fly.lambda_per_s", n.lambda_per_s)?;
        positive("neural_fly.r", n.r)?;
        positive("neural_fly.q", n.q)?;
        positive("neural_fly.p0", n.p0)?;
        let x = &self.excitation;
        if !(x.amplitude_mps2.is_finite()
            && x.amplitude_mps2 > 0.0
            && x.amplitude_mps2 <= MAX_EXCITATION_MPS2)
        {
            return Err((
                "excitation.amplitude_mps2",
                format!(
                    "expected a number in (0, {MAX_EXCITATION_MPS2}], got {}",
                    x.amplitude_mps2
                ),
            ));
        }
        positive("excitation.frequency_hz", x.frequency_hz)?;
        positive("excitation.ramp_s", x.ramp_s)?;
        positive("excitation.hold_s", x.hold_s)?;
        positive("excitation.max_s", x.max_s)?;
        let bound = n.q / (2.0 * n.lambda_per_s);
        if n.p0 > bound {
            return Err((
                "neural_fly.p0",
                format!(
                    "Theorem 3 needs p0 <= q / (2 lambda) = {bound}, got {}",
                    n.p0
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate() {
        EstimatorConfig::default().validate().unwrap();
    }

    #[test]
    fn the_shipped_file_is_the_defaults() {
        let path = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/params/estimator.toml"
        ));
        assert_eq!(
            EstimatorConfig::load(path).unwrap(),
            EstimatorConfig::default()
        );
    }

    #[test]
    fn errors_name_file_line_and_field() {
        let file = Path::new("estimator.toml");
        let text = "[neural_fly]\nlambda_per_s = 0.1\nq = 0.5\np0 = 9.0\n";
        let err = EstimatorConfig::parse(text, file).unwrap_err().to_string();
        assert!(
            err.starts_with("estimator.toml:4: field `neural_fly.p0`"),
            "{err}"
        );

        let err = EstimatorConfig::parse("[effectiveness]\nzeta = \"high\"\n", file)
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("estimator.toml:2:"), "{err}");

        let err = EstimatorConfig::parse("[rpm]\nenabled = true\nmargin = 1.5\n", file)
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("estimator.toml:3: field `rpm.margin`"),
            "{err}"
        );

        let text = "[detection]\ndrift_sigma = 8.0\nthreshold_sigma_s = -0.5\n";
        let err = EstimatorConfig::parse(text, file).unwrap_err().to_string();
        assert!(
            err.starts_with("estimator.toml:3: field `detection.threshold_sigma_s`"),
            "{err}"
        );

        let err = EstimatorConfig::parse("[rpm]\nenabeld = true\n", file)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("estimator.toml:2:") && err.contains("enabeld"),
            "{err}"
        );
    }
}
