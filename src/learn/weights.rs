//! Writes φ as the `nfft-phi-v1` safetensors file the estimator loads (docs/estimator.md §3),
//! with the project's own safetensors writer.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::estimate::safetensors::{Safetensors, Tensor};

#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("{file}: cannot write: {source}")]
    Write {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("layer {layer}: weight holds {got} values, shape [{outputs}, {inputs}] needs {}", outputs * inputs)]
    Shape {
        layer: usize,
        outputs: usize,
        inputs: usize,
        got: usize,
    },
}

/// One dense layer, weight row-major [outputs, inputs].
#[derive(Clone, Debug, PartialEq)]
pub struct DenseLayer {
    pub inputs: usize,
    pub outputs: usize,
    pub weight: Vec<f64>,
    pub bias: Vec<f64>,
}

/// Everything the file says besides the tensors.
#[derive(Clone, Debug, PartialEq)]
pub struct PhiMetadata {
    pub input_layout: String,
    pub motor_count: usize,
    pub h: usize,
    pub output_frame: &'static str,
    pub input_mean: Vec<f64>,
    pub input_std: Vec<f64>,
    /// Free-form provenance: data files, hyperparameters, seed, scores.
    pub extra: BTreeMap<String, String>,
}

fn list(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:e}"))
        .collect::<Vec<_>>()
        .join(",")
}

pub fn to_safetensors(
    layers: &[DenseLayer],
    meta: &PhiMetadata,
) -> Result<Safetensors, WeightsError> {
    let mut st = Safetensors::default();
    for (k, l) in layers.iter().enumerate() {
        if l.weight.len() != l.inputs * l.outputs || l.bias.len() != l.outputs {
            return Err(WeightsError::Shape {
                layer: k,
                outputs: l.outputs,
                inputs: l.inputs,
                got: l.weight.len(),
            });
        }
        st.tensors.insert(
            format!("phi.{k}.weight"),
            Tensor {
                shape: vec![l.outputs, l.inputs],
                data: l.weight.clone(),
            },
        );
        st.tensors.insert(
            format!("phi.{k}.bias"),
            Tensor {
                shape: vec![l.outputs],
                data: l.bias.clone(),
            },
        );
    }
    let mut md = meta.extra.clone();
    md.insert("format".into(), "nfft-phi-v1".into());
    md.insert("activation".into(), "relu".into());
    md.insert("input_layout".into(), meta.input_layout.clone());
    md.insert("motor_count".into(), meta.motor_count.to_string());
    md.insert("h".into(), meta.h.to_string());
    md.insert("output_frame".into(), meta.output_frame.into());
    md.insert("input_mean".into(), list(&meta.input_mean));
    md.insert("input_std".into(), list(&meta.input_std));
    st.metadata = md;
    Ok(st)
}

pub fn write(path: &Path, layers: &[DenseLayer], meta: &PhiMetadata) -> Result<(), WeightsError> {
    let st = to_safetensors(layers, meta)?;
    std::fs::write(path, st.to_bytes()).map_err(|source| WeightsError::Write {
        file: path.to_path_buf(),
        source,
    })
}
