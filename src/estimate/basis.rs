//! φ(x, u): the basis functions of Neural-Fly's residual-force model F = φᵀa.
//!
//! Two kinds: a fixed analytic drag basis (the default when no trained model is given), and an
//! MLP trained by DAIML, loaded from a safetensors file whose layout is given in
//! docs/estimator.md. Evaluation allocates nothing: the MLP's layer buffers are sized at load.

use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};
use thiserror::Error;

use super::neural_fly::MAX_H;
use super::safetensors::{Safetensors, SafetensorsError};
use crate::model::MAX_MOTORS;

#[derive(Debug, Error)]
pub enum BasisError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}: {source}")]
    Format {
        file: String,
        source: SafetensorsError,
    },
    #[error("{file}: {message}")]
    Invalid { file: String, message: String },
}

/// The frame a basis predicts force in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ForceFrame {
    Body,
    Ned,
}

/// The state φ sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BasisInput {
    pub velocity_ned_mps: Vector3<f64>,
    pub body_to_ned: UnitQuaternion<f64>,
    pub motor_count: usize,
    pub thrust_fraction: [f64; MAX_MOTORS],
    pub pwm_us: [f64; MAX_MOTORS],
}

pub trait Basis: Send {
    /// h: basis functions including the constant one.
    fn h(&self) -> usize;
    fn frame(&self) -> ForceFrame;
    /// Writes φ(x) (length h) into `out`.
    fn eval(&mut self, x: &BasisInput, out: &mut [f64]);
    /// The â the adaptation starts from (h rows), when the basis knows one.
    fn prior(&self) -> Option<Vec<[f64; 3]>> {
        None
    }
}

/// Body-frame aerodynamic drag: φ = [v_b / v_ref, |v_b|·v_b / v_ref², 1] (h = 7), v_ref = 10 m/s.
/// With one column of a per force axis this spans linear (rotor) drag, quadratic (parasitic)
/// drag, their cross-axis couplings and a constant bias (mass and thrust-curve error). The
/// scaling keeps every feature O(1) in normal flight so that one R and Q suit them all.
#[derive(Clone, Copy, Debug, Default)]
pub struct DragBasis {
    /// Linear drag coefficient per body axis, N/(m/s): the prior for â.
    pub linear_n_per_mps: [f64; 3],
    /// Quadratic drag coefficient per body axis, N/(m/s)².
    pub quadratic_n_per_mps2: [f64; 3],
}

/// Velocity scale of the drag features, m/s.
pub const DRAG_V_REF_MPS: f64 = 10.0;

impl Basis for DragBasis {
    fn h(&self) -> usize {
        7
    }

    fn frame(&self) -> ForceFrame {
        ForceFrame::Body
    }

    fn eval(&mut self, x: &BasisInput, out: &mut [f64]) {
        let v = x.body_to_ned.inverse_transform_vector(&x.velocity_ned_mps) / DRAG_V_REF_MPS;
        let speed = v.norm();
        out[0] = v.x;
        out[1] = v.y;
        out[2] = v.z;
        out[3] = speed * v.x;
        out[4] = speed * v.y;
        out[5] = speed * v.z;
        out[6] = 1.0;
    }

    fn prior(&self) -> Option<Vec<[f64; 3]>> {
        let mut a = vec![[0.0; 3]; 7];
        for ax in 0..3 {
            a[ax][ax] = -self.linear_n_per_mps[ax] * DRAG_V_REF_MPS;
            a[3 + ax][ax] = -self.quadratic_n_per_mps2[ax] * DRAG_V_REF_MPS * DRAG_V_REF_MPS;
        }
        Some(a)
    }
}

/// One group of MLP inputs, in file order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputGroup {
    VelocityNed,
    VelocityBody,
    QuaternionWxyz,
    PwmDiv1000,
    ThrustFraction,
}

impl InputGroup {
    pub fn parse(token: &str) -> Option<Self> {
        Some(match token.trim() {
            "v_ned" => InputGroup::VelocityNed,
            "v_body" => InputGroup::VelocityBody,
            "q_wxyz" => InputGroup::QuaternionWxyz,
            "pwm_div_1000" => InputGroup::PwmDiv1000,
            "u" => InputGroup::ThrustFraction,
            _ => return None,
        })
    }

    pub fn width(self, motors: usize) -> usize {
        match self {
            InputGroup::VelocityNed | InputGroup::VelocityBody => 3,
            InputGroup::QuaternionWxyz => 4,
            InputGroup::PwmDiv1000 | InputGroup::ThrustFraction => motors,
        }
    }
}

/// Writes the MLP's raw inputs (before normalisation) for `layout` into `out`; returns how
/// many. The trainer (`nfft train`) builds its inputs with this too, so they match in flight.
pub fn raw_inputs(layout: &[InputGroup], motors: usize, x: &BasisInput, out: &mut [f64]) -> usize {
    let mut n = 0;
    let q = x.body_to_ned.quaternion();
    for g in layout {
        match g {
            InputGroup::VelocityNed => {
                out[n..n + 3].copy_from_slice(x.velocity_ned_mps.as_slice());
            }
            InputGroup::VelocityBody => {
                let v = x.body_to_ned.inverse_transform_vector(&x.velocity_ned_mps);
                out[n..n + 3].copy_from_slice(v.as_slice());
            }
            InputGroup::QuaternionWxyz => {
                out[n..n + 4].copy_from_slice(&[q.w, q.i, q.j, q.k]);
            }
            InputGroup::PwmDiv1000 => {
                for i in 0..motors {
                    out[n + i] = x.pwm_us[i] / 1000.0;
                }
            }
            InputGroup::ThrustFraction => {
                out[n..n + motors].copy_from_slice(&x.thrust_fraction[..motors]);
            }
        }
        n += g.width(motors);
    }
    n
}

struct Layer {
    inputs: usize,
    outputs: usize,
    /// Row-major outputs × inputs.
    weight: Vec<f64>,
    bias: Vec<f64>,
}

/// A DAIML-trained φ: ReLU MLP, output h − 1 features, then the constant 1 appended.
pub struct MlpBasis {
    layout: Vec<InputGroup>,
    motors: usize,
    mean: Vec<f64>,
    inv_std: Vec<f64>,
    layers: Vec<Layer>,
    frame: ForceFrame,
    h: usize,
    buf_a: Vec<f64>,
    buf_b: Vec<f64>,
}

impl MlpBasis {
    pub fn load(path: &Path, motor_count: usize) -> Result<Self, BasisError> {
        let file = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| BasisError::Io {
            file: file.clone(),
            source,
        })?;
        let st = Safetensors::parse(&bytes).map_err(|source| BasisError::Format {
            file: file.clone(),
            source,
        })?;
        Self::from_safetensors(&st, motor_count)
            .map_err(|message| BasisError::Invalid { file, message })
    }

    /// Builds and validates; the error says what was expected and what came.
    pub fn from_safetensors(st: &Safetensors, motor_count: usize) -> Result<Self, String> {
        let meta = |k: &str| {
            st.metadata
                .get(k)
                .ok_or_else(|| format!("metadata `{k}` missing"))
        };
        let format = meta("format")?;
        if format != "nfft-phi-v1" {
            return Err(format!(
                "metadata `format`: expected nfft-phi-v1, got {format}"
            ));
        }
        let activation = st
            .metadata
            .get("activation")
            .map(String::as_str)
            .unwrap_or("relu");
        if activation != "relu" {
            return Err(format!(
                "metadata `activation`: expected relu, got {activation}"
            ));
        }
        let motors: usize = meta("motor_count")?
            .parse()
            .map_err(|_| "metadata `motor_count` is not an integer".to_string())?;
        if motors != motor_count {
            return Err(format!("metadata `motor_count`: the vehicle has {motor_count} motors, the model was trained for {motors}"));
        }
        let h: usize = meta("h")?
            .parse()
            .map_err(|_| "metadata `h` is not an integer".to_string())?;
        if !(2..=MAX_H).contains(&h) {
            return Err(format!("metadata `h`: expected 2..={MAX_H}, got {h}"));
        }
        let frame = match meta("output_frame")?.as_str() {
            "body" => ForceFrame::Body,
            "ned" => ForceFrame::Ned,
            other => {
                return Err(format!(
                    "metadata `output_frame`: expected body or ned, got {other}"
                ))
            }
        };
        let mut layout = Vec::new();
        for token in meta("input_layout")?.split(',') {
            layout.push(InputGroup::parse(token).ok_or_else(|| {
                format!("metadata `input_layout`: unknown group `{}` (expected v_ned, v_body, q_wxyz, pwm_div_1000, u)", token.trim())
            })?);
        }
        let input_dim: usize = layout.iter().map(|g| g.width(motors)).sum();
        let parse_list = |k: &str, default: f64| -> Result<Vec<f64>, String> {
            match st.metadata.get(k) {
                None => Ok(vec![default; input_dim]),
                Some(s) => {
                    let v: Result<Vec<f64>, _> =
                        s.split(',').map(|x| x.trim().parse::<f64>()).collect();
                    let v =
                        v.map_err(|_| format!("metadata `{k}`: expected comma-separated numbers"))?;
                    if v.len() != input_dim || v.iter().any(|x| !x.is_finite()) {
                        return Err(format!(
                            "metadata `{k}`: expected {input_dim} finite numbers, got {}",
                            v.len()
                        ));
                    }
                    Ok(v)
                }
            }
        };
        let mean = parse_list("input_mean", 0.0)?;
        let std = parse_list("input_std", 1.0)?;
        if std.iter().any(|s| *s <= 0.0) {
            return Err("metadata `input_std`: every entry must be > 0".into());
        }
        let mut layers = Vec::new();
        let mut width = input_dim;
        for k in 0.. {
            let (wn, bn) = (format!("phi.{k}.weight"), format!("phi.{k}.bias"));
            let Some(w) = st.tensors.get(&wn) else { break };
            let b = st
                .tensors
                .get(&bn)
                .ok_or_else(|| format!("tensor `{bn}` missing"))?;
            if w.shape.len() != 2 || w.shape[1] != width {
                return Err(format!(
                    "tensor `{wn}`: expected shape [_, {width}], got {:?}",
                    w.shape
                ));
            }
            if b.shape != [w.shape[0]] {
                return Err(format!(
                    "tensor `{bn}`: expected shape [{}], got {:?}",
                    w.shape[0], b.shape
                ));
            }
            if w.data.iter().chain(&b.data).any(|v| !v.is_finite()) {
                return Err(format!("layer {k} holds NaN or infinite weights"));
            }
            layers.push(Layer {
                inputs: width,
                outputs: w.shape[0],
                weight: w.data.clone(),
                bias: b.data.clone(),
            });
            width = w.shape[0];
        }
        if layers.is_empty() {
            return Err("tensor `phi.0.weight` missing".into());
        }
        if width != h - 1 {
            return Err(format!(
                "last layer has {width} outputs; metadata `h` = {h} needs {}",
                h - 1
            ));
        }
        let widest = layers
            .iter()
            .map(|l| l.outputs.max(l.inputs))
            .max()
            .unwrap_or(0);
        Ok(MlpBasis {
            layout,
            motors,
            inv_std: std.iter().map(|s| 1.0 / s).collect(),
            mean,
            layers,
            frame,
            h,
            buf_a: vec![0.0; widest],
            buf_b: vec![0.0; widest],
        })
    }
}

impl Basis for MlpBasis {
    fn h(&self) -> usize {
        self.h
    }

    fn frame(&self) -> ForceFrame {
        self.frame
    }

    fn eval(&mut self, x: &BasisInput, out: &mut [f64]) {
        let n = raw_inputs(&self.layout, self.motors, x, &mut self.buf_a);
        for i in 0..n {
            self.buf_a[i] = (self.buf_a[i] - self.mean[i]) * self.inv_std[i];
        }
        let last = self.layers.len() - 1;
        for (k, l) in self.layers.iter().enumerate() {
            for o in 0..l.outputs {
                let row = &l.weight[o * l.inputs..(o + 1) * l.inputs];
                let mut s = l.bias[o];
                for (w, v) in row.iter().zip(&self.buf_a[..l.inputs]) {
                    s += w * v;
                }
                self.buf_b[o] = if k < last { s.max(0.0) } else { s };
            }
            std::mem::swap(&mut self.buf_a, &mut self.buf_b);
        }
        out[..self.h - 1].copy_from_slice(&self.buf_a[..self.h - 1]);
        out[self.h - 1] = 1.0;
    }
}
