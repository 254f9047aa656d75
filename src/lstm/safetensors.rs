//! A minimal reader and writer of the `.safetensors` format (little-endian `f32` tensors
//! only, which is what the LSTM model file holds).
//!
//! Layout: an 8-byte little-endian header length `n`, `n` bytes of JSON mapping each tensor
//! name to `{"dtype", "shape", "data_offsets": [begin, end]}` (offsets relative to the start
//! of the data section) plus an optional `"__metadata__"` string → string map, then the
//! data section.

use std::collections::BTreeMap;

use super::LstmError;

/// Upper bound on the JSON header size: far above any real model header, it stops a corrupt
/// length field from driving a huge allocation.
const MAX_HEADER_BYTES: u64 = 16 * 1024 * 1024;

/// One decoded `f32` tensor: shape and row-major values.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    /// Shape, outermost dimension first.
    pub shape: Vec<usize>,
    /// Values in row-major (C) order.
    pub data: Vec<f32>,
}

/// A decoded file: tensors by name and the `__metadata__` map.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TensorFile {
    /// Tensors by name.
    pub tensors: BTreeMap<String, Tensor>,
    /// The `__metadata__` string map (empty when absent).
    pub metadata: BTreeMap<String, String>,
}

impl TensorFile {
    /// Parses a safetensors byte buffer. Only `F32` tensors are accepted; every offset and
    /// length is checked against the buffer.
    pub fn parse(bytes: &[u8]) -> Result<Self, LstmError> {
        let fmt = |m: String| LstmError::Format(m);
        if bytes.len() < 8 {
            return Err(fmt(format!("file of {} bytes has no header", bytes.len())));
        }
        let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
        if n > MAX_HEADER_BYTES || n > (bytes.len() - 8) as u64 {
            return Err(fmt(format!(
                "header length {n} exceeds the file ({} bytes)",
                bytes.len()
            )));
        }
        let header = &bytes[8..8 + n as usize];
        let data = &bytes[8 + n as usize..];
        let json: serde_json::Value =
            serde_json::from_slice(header).map_err(|e| fmt(format!("header is not JSON: {e}")))?;
        let obj = json
            .as_object()
            .ok_or_else(|| fmt("header is not a JSON object".into()))?;
        let mut out = TensorFile::default();
        for (name, v) in obj {
            if name == "__metadata__" {
                let m = v
                    .as_object()
                    .ok_or_else(|| fmt("__metadata__ is not an object".into()))?;
                for (k, s) in m {
                    let s = s
                        .as_str()
                        .ok_or_else(|| fmt(format!("metadata {k:?} is not a string")))?;
                    out.metadata.insert(k.clone(), s.to_owned());
                }
                continue;
            }
            let dtype = v.get("dtype").and_then(|d| d.as_str()).unwrap_or("");
            if dtype != "F32" {
                return Err(LstmError::Dtype {
                    name: name.clone(),
                    dtype: dtype.to_owned(),
                });
            }
            let shape: Vec<usize> = v
                .get("shape")
                .and_then(|s| s.as_array())
                .ok_or_else(|| fmt(format!("tensor {name:?} has no shape")))?
                .iter()
                .map(|d| d.as_u64().map(|d| d as usize))
                .collect::<Option<_>>()
                .ok_or_else(|| fmt(format!("tensor {name:?} has a bad shape")))?;
            let offs: Vec<u64> = v
                .get("data_offsets")
                .and_then(|s| s.as_array())
                .and_then(|a| a.iter().map(|d| d.as_u64()).collect::<Option<Vec<_>>>())
                .filter(|a| a.len() == 2)
                .ok_or_else(|| fmt(format!("tensor {name:?} has bad data_offsets")))?;
            let (b, e) = (offs[0], offs[1]);
            let count = shape
                .iter()
                .try_fold(1usize, |acc, &d| acc.checked_mul(d))
                .ok_or_else(|| fmt(format!("tensor {name:?} shape overflows")))?;
            if e < b || e > data.len() as u64 || (e - b) != (count as u64) * 4 {
                return Err(fmt(format!(
                    "tensor {name:?}: offsets [{b}, {e}] do not fit shape {shape:?} in a \
                     data section of {} bytes",
                    data.len()
                )));
            }
            let raw = &data[b as usize..e as usize];
            let values = raw
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                .collect();
            out.tensors.insert(
                name.clone(),
                Tensor {
                    shape,
                    data: values,
                },
            );
        }
        Ok(out)
    }

    /// Serializes to safetensors bytes (tensors in name order, 8-byte aligned header).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut header = serde_json::Map::new();
        if !self.metadata.is_empty() {
            let m: serde_json::Map<String, serde_json::Value> = self
                .metadata
                .iter()
                .map(|(k, v)| (k.clone(), serde_json::Value::String(v.clone())))
                .collect();
            header.insert("__metadata__".into(), serde_json::Value::Object(m));
        }
        let mut off = 0usize;
        for (name, t) in &self.tensors {
            let len = t.data.len() * 4;
            header.insert(
                name.clone(),
                serde_json::json!({
                    "dtype": "F32",
                    "shape": t.shape,
                    "data_offsets": [off, off + len],
                }),
            );
            off += len;
        }
        let mut h = serde_json::to_vec(&serde_json::Value::Object(header))
            .expect("a JSON map of strings and numbers serializes");
        while !h.len().is_multiple_of(8) {
            h.push(b' ');
        }
        let mut out = Vec::with_capacity(8 + h.len() + off);
        out.extend_from_slice(&(h.len() as u64).to_le_bytes());
        out.extend_from_slice(&h);
        for t in self.tensors.values() {
            for v in &t.data {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }
}
