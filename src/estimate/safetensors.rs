//! A small reader and writer of the safetensors format (huggingface/safetensors):
//! an 8-byte little-endian header length N, N bytes of JSON
//! `{"name": {"dtype": "F32"|"F64", "shape": [...], "data_offsets": [begin, end]}, ...,
//!   "__metadata__": {"key": "value", ...}}`, then the raw little-endian tensor bytes, the
//! offsets counting from the end of the header. Only F32 and F64 are read: that is what φ needs.

use std::collections::BTreeMap;

use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum SafetensorsError {
    #[error("safetensors: file is {0} bytes, too short for the 8-byte header length")]
    Short(usize),
    #[error("safetensors: header claims {claimed} bytes but only {available} follow")]
    HeaderLength { claimed: u64, available: usize },
    #[error("safetensors: header is not valid JSON: {0}")]
    Json(String),
    #[error("safetensors: tensor `{name}`: {message}")]
    Tensor { name: String, message: String },
}

/// One tensor, converted to f64.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Safetensors {
    pub tensors: BTreeMap<String, Tensor>,
    pub metadata: BTreeMap<String, String>,
}

#[derive(serde::Deserialize)]
struct Entry {
    dtype: String,
    shape: Vec<usize>,
    data_offsets: [usize; 2],
}

impl Safetensors {
    pub fn parse(bytes: &[u8]) -> Result<Self, SafetensorsError> {
        if bytes.len() < 8 {
            return Err(SafetensorsError::Short(bytes.len()));
        }
        let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
        let rest = &bytes[8..];
        if n > rest.len() as u64 {
            return Err(SafetensorsError::HeaderLength {
                claimed: n,
                available: rest.len(),
            });
        }
        let (header, data) = rest.split_at(n as usize);
        let json: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(header).map_err(|e| SafetensorsError::Json(e.to_string()))?;
        let mut out = Safetensors::default();
        for (name, value) in json {
            if name == "__metadata__" {
                let meta: BTreeMap<String, String> = serde_json::from_value(value)
                    .map_err(|e| SafetensorsError::Json(format!("__metadata__: {e}")))?;
                out.metadata = meta;
                continue;
            }
            let bad = |message: String| SafetensorsError::Tensor {
                name: name.clone(),
                message,
            };
            let e: Entry = serde_json::from_value(value).map_err(|e| bad(e.to_string()))?;
            let [begin, end] = e.data_offsets;
            if begin > end || end > data.len() {
                return Err(bad(format!(
                    "data_offsets [{begin}, {end}] outside the {} data bytes",
                    data.len()
                )));
            }
            let raw = &data[begin..end];
            let count: usize = e.shape.iter().product();
            let values: Vec<f64> = match e.dtype.as_str() {
                "F64" => raw
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().expect("8")))
                    .collect(),
                "F32" => raw
                    .chunks_exact(4)
                    .map(|c| f64::from(f32::from_le_bytes(c.try_into().expect("4"))))
                    .collect(),
                other => return Err(bad(format!("expected dtype F32 or F64, got {other}"))),
            };
            let width = if e.dtype == "F64" { 8 } else { 4 };
            if values.len() != count || raw.len() != count * width {
                return Err(bad(format!(
                    "shape {:?} needs {} bytes, data holds {}",
                    e.shape,
                    count * width,
                    raw.len()
                )));
            }
            out.tensors.insert(
                name.clone(),
                Tensor {
                    shape: e.shape,
                    data: values,
                },
            );
        }
        Ok(out)
    }

    /// Serialises every tensor as F64.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut header = serde_json::Map::new();
        let mut data = Vec::new();
        for (name, t) in &self.tensors {
            let begin = data.len();
            for v in &t.data {
                data.extend_from_slice(&v.to_le_bytes());
            }
            header.insert(
                name.clone(),
                serde_json::json!({ "dtype": "F64", "shape": t.shape, "data_offsets": [begin, data.len()] }),
            );
        }
        if !self.metadata.is_empty() {
            header.insert(
                "__metadata__".into(),
                serde_json::to_value(&self.metadata).expect("strings"),
            );
        }
        let mut h = serde_json::Value::Object(header).to_string().into_bytes();
        // The format pads the header with spaces to an 8-byte boundary.
        while !h.len().is_multiple_of(8) {
            h.push(b' ');
        }
        let mut out = Vec::with_capacity(8 + h.len() + data.len());
        out.extend_from_slice(&(h.len() as u64).to_le_bytes());
        out.extend_from_slice(&h);
        out.extend_from_slice(&data);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_f32() {
        let mut st = Safetensors::default();
        st.tensors.insert(
            "w".into(),
            Tensor {
                shape: vec![2, 2],
                data: vec![1.0, -2.0, 3.5, 4.0],
            },
        );
        st.metadata.insert("h".into(), "3".into());
        let back = Safetensors::parse(&st.to_bytes()).unwrap();
        assert_eq!(back, st);

        // A hand-made F32 file, as PyTorch/candle would write it.
        let header = br#"{"b":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}}"#;
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(header);
        bytes.extend_from_slice(&1.5f32.to_le_bytes());
        bytes.extend_from_slice(&(-0.25f32).to_le_bytes());
        let st = Safetensors::parse(&bytes).unwrap();
        assert_eq!(st.tensors["b"].data, vec![1.5, -0.25]);
    }

    #[test]
    fn corrupt_files_are_refused() {
        assert_eq!(Safetensors::parse(&[1, 2]), Err(SafetensorsError::Short(2)));
        let mut bytes = 100u64.to_le_bytes().to_vec();
        bytes.extend_from_slice(b"{}");
        assert!(matches!(
            Safetensors::parse(&bytes),
            Err(SafetensorsError::HeaderLength { .. })
        ));
        let header = br#"{"b":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}}"#;
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(header);
        bytes.extend_from_slice(&[0u8; 8]);
        let err = Safetensors::parse(&bytes).unwrap_err().to_string();
        assert!(err.contains("tensor `b`"), "{err}");
    }
}
