//! The vehicle file (TOML) and what is derived from it: B0, the nominal mixer factors, hover.

use std::ops::Range;
use std::path::Path;

use nalgebra::{Matrix3, Matrix4xX, Vector3};
use serde::Deserialize;
use toml::Spanned;

use super::error::ModelError;
use super::factors::{FactorTable, MotorFactors, MAX_MOTORS};
use super::normalise::normalise_rpy_factors;
use super::output_chain::OutputChain;
use super::toml_spans::{field_in_message, key_on_line, line_of};

/// Standard gravity, m/s² (ArduPilot's GRAVITY_MSS).
pub const GRAVITY_MSS: f64 = 9.80665;

/// Which way a propeller turns seen from above; sets the sign of its reaction torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Spin {
    Cw,
    Ccw,
}

impl Spin {
    /// ArduPilot's AP_MOTORS_MATRIX_YAW_FACTOR_CCW (+1) / _CW (−1).
    pub fn yaw_dir(self) -> f64 {
        match self {
            Spin::Ccw => 1.0,
            Spin::Cw => -1.0,
        }
    }
}

/// How a rotor's reaction torque depends on its command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum YawTorqueModel {
    /// torque = k_q · thrust (the usual propeller model).
    #[default]
    Constant,
    /// torque = k_q · throttle_ratio · thrust, as ArduPilot SITL computes it
    /// (libraries/SITL/SIM_Motor.cpp: `yaw_scale = 0.05·diagonal_size·thrust`, times the command).
    SitlCommandScaled,
}

/// One rotor, in body FRD coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct Rotor {
    /// ArduPilot motor number, 1-based (driven by SERVOn with SERVOn_FUNCTION 32+n).
    pub motor: u8,
    pub position_m: Vector3<f64>,
    /// Unit vector along which the rotor pushes the body (−z for a level rotor).
    pub thrust_axis: Vector3<f64>,
    pub spin: Spin,
    pub max_thrust_n: f64,
    /// Reaction torque per newton of thrust, metres.
    pub k_q_m: f64,
    /// First-order lag of rotor thrust, seconds (0: none).
    pub time_constant_s: f64,
    /// Largest change of throttle ratio per second (0: unlimited), as SITL's `slew_max`.
    pub slew_max_per_s: f64,
    /// Physical thrust curve: thrust/max = (1−e)·r + e·r² for throttle ratio r.
    pub prop_expo: f64,
}

/// Aerodynamic constants of the simulated vehicle (libraries/SITL/SIM_Frame.cpp's drag model).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Aero {
    /// Body drag area × Cd, m²: F = ½·ρ·areaCd·v² on each body axis.
    #[serde(default)]
    pub body_drag_area_m2: f64,
    /// Rotor (momentum) drag, per rotor: F = −k·v_rotor·√T, in N/((m/s)·√N).
    #[serde(default)]
    pub rotor_drag_k: f64,
    /// Rotational air resistance, 1/s: angular acceleration −k·ω.
    #[serde(default)]
    pub rotational_damping_per_s: f64,
    /// Rotor outflow speed at full thrust, m/s; inflow from above reduces thrust by
    /// (v_in / v_max)² of max thrust. 0 disables it.
    #[serde(default)]
    pub outflow_velocity_max_mps: f64,
    #[serde(default = "default_air_density")]
    pub air_density_kg_m3: f64,
}

fn default_air_density() -> f64 {
    1.225
}

impl Default for Aero {
    fn default() -> Self {
        Aero {
            body_drag_area_m2: 0.0,
            rotor_drag_k: 0.0,
            rotational_damping_per_s: 0.0,
            outflow_velocity_max_mps: 0.0,
            air_density_kg_m3: default_air_density(),
        }
    }
}

/// What an ESC's rpm telemetry says about its rotor's thrust (the `[esc_rpm]` table).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RpmLaw {
    /// A real propeller: thrust ∝ rpm², so rpm/rpm_at_full = √(thrust fraction).
    #[default]
    ThrustSquared,
    /// ArduPilot SITL (SIM_Frame.cpp): rpm = command × SIM_VIB_MOT_MAX × 60, linear in the
    /// motor's throttle ratio c, whose thrust is the rotor's (1 − e)·c + e·c² (`prop_expo`).
    LinearInCommand,
}

/// The `[esc_rpm]` table: how to read ESC telemetry as a thrust measurement.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EscRpm {
    #[serde(default)]
    pub law: RpmLaw,
    /// rpm at full command (throttle ratio 1, which is full thrust too). 0: calibrated online
    /// from healthy flight.
    #[serde(default)]
    pub rpm_at_full: f64,
}

/// A vehicle read from a file in params/.
#[derive(Clone, Debug, PartialEq)]
pub struct Vehicle {
    pub name: String,
    mass_kg: f64,
    inertia_kg_m2: Matrix3<f64>,
    rotors: Vec<Rotor>,
    output: OutputChain,
    pub aero: Aero,
    pub yaw_torque_model: YawTorqueModel,
    /// How the simulated flight controller is tuned for this airframe (`[fc]`).
    pub fc_tune: FcTune,
    /// How its ESC telemetry relates rpm to thrust (`[esc_rpm]`).
    pub esc_rpm: EscRpm,
}

/// The `[fc]` table: the tune of the simulated flight controller.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FcTune {
    /// Rate-loop gain as a fraction of the loop gain ArduCopter's defaults have on SITL's octa
    /// (1: the same loop gain; a large airframe is tuned softer).
    #[serde(default = "one")]
    pub rate_loop_gain: f64,
}

fn one() -> f64 {
    1.0
}

impl Default for FcTune {
    fn default() -> Self {
        FcTune {
            rate_loop_gain: 1.0,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVehicle {
    name: String,
    mass_kg: Spanned<f64>,
    /// Principal moments [Ixx, Iyy, Izz] in body FRD.
    inertia_kg_m2: Spanned<[f64; 3]>,
    #[serde(default)]
    yaw_torque_model: YawTorqueModel,
    output: Spanned<OutputChain>,
    #[serde(default)]
    aero: Option<Spanned<Aero>>,
    rotor: Vec<Spanned<RawRotor>>,
    #[serde(default)]
    fc: Option<Spanned<FcTune>>,
    #[serde(default)]
    esc_rpm: Option<Spanned<EscRpm>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRotor {
    motor: Spanned<i64>,
    #[serde(default)]
    position_m: Option<Spanned<[f64; 3]>>,
    #[serde(default)]
    angle_deg: Option<Spanned<f64>>,
    #[serde(default)]
    radius_m: Option<Spanned<f64>>,
    #[serde(default)]
    thrust_axis: Option<Spanned<[f64; 3]>>,
    spin: Spin,
    max_thrust_n: Spanned<f64>,
    k_q_m: Spanned<f64>,
    #[serde(default)]
    time_constant_s: Option<Spanned<f64>>,
    #[serde(default)]
    slew_max_per_s: Option<Spanned<f64>>,
    #[serde(default)]
    prop_expo: Option<Spanned<f64>>,
}

/// Builds field errors against one file's text.
struct Blame<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Blame<'_> {
    fn at(&self, span: Range<usize>, field: &str, message: impl Into<String>) -> ModelError {
        ModelError::Field {
            path: self.path.to_path_buf(),
            line: line_of(self.text, span.start),
            field: field.to_string(),
            message: message.into(),
        }
    }

    /// A field inside a table whose span is `table`: point at the line that names it.
    fn in_table(&self, table: Range<usize>, field: &str, message: impl Into<String>) -> ModelError {
        // The span may cover only the header, so look from the table to the end of the file.
        let body = &self.text[table.start..];
        let at = body
            .lines()
            .scan(0usize, |off, l| {
                let start = *off;
                *off += l.len() + 1;
                Some((start, l))
            })
            .find(|(_, l)| l.trim_start().starts_with(field) && l.contains('='))
            .map_or(table.start, |(o, _)| table.start + o);
        self.at(at..at, field, message)
    }

    fn finite_positive<T>(&self, v: &Spanned<T>, x: f64, field: &str) -> Result<f64, ModelError> {
        if x.is_finite() && x > 0.0 {
            Ok(x)
        } else {
            Err(self.at(
                v.span(),
                field,
                format!("expected a finite number > 0, got {x}"),
            ))
        }
    }

    fn finite_nonneg<T>(&self, v: &Spanned<T>, x: f64, field: &str) -> Result<f64, ModelError> {
        if x.is_finite() && x >= 0.0 {
            Ok(x)
        } else {
            Err(self.at(
                v.span(),
                field,
                format!("expected a finite number >= 0, got {x}"),
            ))
        }
    }
}

impl Vehicle {
    /// Reads and checks a vehicle file. Errors name the file, the line and the field.
    pub fn load(path: impl AsRef<Path>) -> Result<Vehicle, ModelError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Vehicle::from_toml_str(&text, path)
    }

    /// Parses vehicle TOML; `path` is only used in error messages.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Vehicle, ModelError> {
        let blame = Blame { path, text };
        let raw: RawVehicle = toml::from_str(text).map_err(|e| {
            let span = e.span().unwrap_or(0..0);
            let field =
                field_in_message(e.message()).unwrap_or_else(|| key_on_line(text, span.start));
            blame.at(span, &field, e.message().trim().to_string())
        })?;

        let mass_kg = blame.finite_positive(&raw.mass_kg, *raw.mass_kg.get_ref(), "mass_kg")?;
        let inertia = *raw.inertia_kg_m2.get_ref();
        if !inertia.iter().all(|v| v.is_finite() && *v > 0.0) {
            return Err(blame.at(
                raw.inertia_kg_m2.span(),
                "inertia_kg_m2",
                format!("expected three finite moments > 0, got {inertia:?}"),
            ));
        }
        let output = *raw.output.get_ref();
        output
            .validate()
            .map_err(|(field, msg)| blame.in_table(raw.output.span(), field, msg))?;
        let aero = match &raw.aero {
            None => Aero::default(),
            Some(a) => {
                let v = *a.get_ref();
                let fields = [
                    ("body_drag_area_m2", v.body_drag_area_m2),
                    ("rotor_drag_k", v.rotor_drag_k),
                    ("rotational_damping_per_s", v.rotational_damping_per_s),
                    ("outflow_velocity_max_mps", v.outflow_velocity_max_mps),
                    ("air_density_kg_m3", v.air_density_kg_m3),
                ];
                for (f, x) in fields {
                    if !(x.is_finite() && x >= 0.0) {
                        return Err(blame.in_table(
                            a.span(),
                            f,
                            format!("expected a finite number >= 0, got {x}"),
                        ));
                    }
                }
                v
            }
        };

        let fc_tune = match &raw.fc {
            None => FcTune::default(),
            Some(t) => {
                let v = *t.get_ref();
                if !(v.rate_loop_gain.is_finite()
                    && v.rate_loop_gain > 0.0
                    && v.rate_loop_gain <= 10.0)
                {
                    return Err(blame.in_table(
                        t.span(),
                        "rate_loop_gain",
                        format!(
                            "expected 0 < rate_loop_gain <= 10, got {}",
                            v.rate_loop_gain
                        ),
                    ));
                }
                v
            }
        };
        let esc_rpm = match &raw.esc_rpm {
            None => EscRpm::default(),
            Some(t) => {
                let v = *t.get_ref();
                if !(v.rpm_at_full.is_finite() && v.rpm_at_full >= 0.0) {
                    return Err(blame.in_table(
                        t.span(),
                        "rpm_at_full",
                        format!(
                            "expected a finite number >= 0 (0: calibrate online), got {}",
                            v.rpm_at_full
                        ),
                    ));
                }
                v
            }
        };
        if raw.rotor.is_empty() || raw.rotor.len() > MAX_MOTORS {
            return Err(ModelError::Vehicle {
                path: path.to_path_buf(),
                message: format!(
                    "expected 1 to {MAX_MOTORS} [[rotor]] tables, got {}",
                    raw.rotor.len()
                ),
            });
        }
        let mut rotors = Vec::with_capacity(raw.rotor.len());
        for r in &raw.rotor {
            rotors.push(rotor_from_raw(&blame, r.get_ref(), &output)?);
        }
        rotors.sort_by_key(|r| r.motor);
        for (i, r) in rotors.iter().enumerate() {
            if r.motor as usize != i + 1 {
                return Err(ModelError::Vehicle {
                    path: path.to_path_buf(),
                    message: format!("expected motors numbered 1..={} once each, but motor {} is missing or repeated", rotors.len(), i + 1),
                });
            }
        }
        let v = Vehicle {
            name: raw.name,
            mass_kg,
            inertia_kg_m2: Matrix3::from_diagonal(&Vector3::from(inertia)),
            rotors,
            output,
            aero,
            yaw_torque_model: raw.yaw_torque_model,
            fc_tune,
            esc_rpm,
        };
        if v.total_lift_n() <= mass_kg * GRAVITY_MSS {
            return Err(ModelError::Vehicle {
                path: path.to_path_buf(),
                message: format!(
                    "rotors lift {:.1} N at full thrust, less than the weight {:.1} N",
                    v.total_lift_n(),
                    mass_kg * GRAVITY_MSS
                ),
            });
        }
        Ok(v)
    }

    pub fn motor_count(&self) -> usize {
        self.rotors.len()
    }

    pub fn mass_kg(&self) -> f64 {
        self.mass_kg
    }

    /// Body-frame inertia tensor, kg·m².
    pub fn inertia(&self) -> Matrix3<f64> {
        self.inertia_kg_m2
    }

    /// Rotors in motor order (index i is motor i+1).
    pub fn rotors(&self) -> &[Rotor] {
        &self.rotors
    }

    pub fn output_chain(&self) -> &OutputChain {
        &self.output
    }

    /// Upward thrust of all rotors at full command, N.
    pub fn total_lift_n(&self) -> f64 {
        self.rotors
            .iter()
            .map(|r| -r.thrust_axis.z * r.max_thrust_n)
            .sum()
    }

    /// Thrust fraction `u` every motor needs to hover, from the physics (not MOT_THST_HOVER).
    pub fn hover_thrust_fraction(&self) -> f64 {
        self.mass_kg * GRAVITY_MSS / self.total_lift_n()
    }

    /// Throttle ratio (after the vehicle's own thrust curve) of rotor `i` at thrust fraction `u`.
    pub fn throttle_ratio_for(&self, i: usize, u: f64) -> f64 {
        let e = self.rotors[i].prop_expo;
        if e == 0.0 {
            return u;
        }
        ((e - 1.0) + ((1.0 - e) * (1.0 - e) + 4.0 * e * u.max(0.0)).sqrt()) / (2.0 * e)
    }

    /// Torque-to-thrust ratio of rotor `i` as B0 uses it: k_q, or for the SITL yaw model k_q
    /// times the hover throttle ratio (its linearisation about hover).
    pub fn effective_k_q_m(&self, i: usize) -> f64 {
        match self.yaw_torque_model {
            YawTorqueModel::Constant => self.rotors[i].k_q_m,
            YawTorqueModel::SitlCommandScaled => {
                self.rotors[i].k_q_m * self.throttle_ratio_for(i, self.hover_thrust_fraction())
            }
        }
    }

    /// Nominal actuation matrix B0 (4 × m), the convention of CONVENTIONS.md: rows are collective
    /// thrust along −z (N), roll, pitch, yaw moment (N·m) per unit `u` of each motor.
    pub fn b0(&self) -> Matrix4xX<f64> {
        let mut b = Matrix4xX::zeros(self.rotors.len());
        for (i, r) in self.rotors.iter().enumerate() {
            let a = r.thrust_axis;
            // Reaction torque opposes the rotor's spin; the spin is about −a for a CCW rotor.
            let m = r.position_m.cross(&a) - a * (r.spin.yaw_dir() * self.effective_k_q_m(i));
            b[(0, i)] = -a.z * r.max_thrust_n;
            b[(1, i)] = m.x * r.max_thrust_n;
            b[(2, i)] = m.y * r.max_thrust_n;
            b[(3, i)] = m.z * r.max_thrust_n;
        }
        b
    }

    /// The frame's mixer factors, normalised as AP_MotorsMatrix::normalise_rpy_factors does at
    /// frame setup: B0's rows taken as raw factors (for a symmetric frame this is exactly
    /// ArduPilot's `add_motor(angle, yaw_factor)` table: roll −sin θ, pitch cos θ, yaw ±1).
    pub fn nominal_factors(&self) -> FactorTable {
        let b = self.b0();
        let mut rows = [MotorFactors::default(); MAX_MOTORS];
        for i in 0..self.rotors.len() {
            rows[i] = MotorFactors {
                throttle: b[(0, i)] as f32,
                roll: b[(1, i)] as f32,
                pitch: b[(2, i)] as f32,
                yaw: b[(3, i)] as f32,
            };
        }
        let mut t =
            FactorTable::new(&rows[..self.rotors.len()]).expect("1..=12 rotors checked at load");
        normalise_rpy_factors(&mut t);
        t
    }
}

fn rotor_from_raw(blame: &Blame, r: &RawRotor, output: &OutputChain) -> Result<Rotor, ModelError> {
    let motor = *r.motor.get_ref();
    if !(1..=MAX_MOTORS as i64).contains(&motor) {
        return Err(blame.at(
            r.motor.span(),
            "motor",
            format!("expected an ArduPilot motor number 1..={MAX_MOTORS}, got {motor}"),
        ));
    }
    let position_m = match (&r.position_m, &r.angle_deg, &r.radius_m) {
        (Some(p), None, None) => {
            let v = *p.get_ref();
            if !v.iter().all(|x| x.is_finite()) {
                return Err(blame.at(
                    p.span(),
                    "position_m",
                    format!("expected finite coordinates, got {v:?}"),
                ));
            }
            Vector3::from(v)
        }
        (None, Some(a), Some(rad)) => {
            let ang = *a.get_ref();
            if !ang.is_finite() {
                return Err(blame.at(
                    a.span(),
                    "angle_deg",
                    format!("expected a finite angle, got {ang}"),
                ));
            }
            let rad_m = blame.finite_nonneg(rad, *rad.get_ref(), "radius_m")?;
            // Angle measured from the nose, positive to the right, as AP_MotorsMatrix::add_motor.
            let t = ang.to_radians();
            Vector3::new(t.cos() * rad_m, t.sin() * rad_m, 0.0)
        }
        _ => {
            return Err(blame.at(
                r.motor.span(),
                "position_m",
                "expected either position_m, or angle_deg with radius_m",
            ));
        }
    };
    let thrust_axis = match &r.thrust_axis {
        None => Vector3::new(0.0, 0.0, -1.0),
        Some(a) => {
            let v = Vector3::from(*a.get_ref());
            let n = v.norm();
            if !(n.is_finite() && n > 1e-6) {
                return Err(blame.at(
                    a.span(),
                    "thrust_axis",
                    format!("expected a non-zero finite vector, got {v:?}"),
                ));
            }
            if v.z >= 0.0 {
                return Err(blame.at(
                    a.span(),
                    "thrust_axis",
                    "expected a component up the body (negative z)",
                ));
            }
            v / n
        }
    };
    let max_thrust_n =
        blame.finite_positive(&r.max_thrust_n, *r.max_thrust_n.get_ref(), "max_thrust_n")?;
    let k_q_m = blame.finite_nonneg(&r.k_q_m, *r.k_q_m.get_ref(), "k_q_m")?;
    let time_constant_s = match &r.time_constant_s {
        None => 0.0,
        Some(v) => blame.finite_nonneg(v, *v.get_ref(), "time_constant_s")?,
    };
    let slew_max_per_s = match &r.slew_max_per_s {
        None => 0.0,
        Some(v) => blame.finite_nonneg(v, *v.get_ref(), "slew_max_per_s")?,
    };
    let prop_expo = match &r.prop_expo {
        None => output.thrust_expo,
        Some(v) => {
            let e = *v.get_ref();
            if !(e.is_finite() && (0.0..=1.0).contains(&e)) {
                return Err(blame.at(v.span(), "prop_expo", format!("expected 0..1, got {e}")));
            }
            e
        }
    };
    Ok(Rotor {
        motor: motor as u8,
        position_m,
        thrust_axis,
        spin: r.spin,
        max_thrust_n,
        k_q_m,
        time_constant_s,
        slew_max_per_s,
        prop_expo,
    })
}
