//! Making and reading tensors: float32 and int64, stored as little-endian `raw_data`.

use super::proto::tensor_proto::DataType;
use super::proto::TensorProto;
use super::validate;
use super::OnnxError;

/// A float32 tensor named `name` with shape `dims`; errors if `data` does not fill the shape.
pub fn tensor_f32(name: &str, dims: &[i64], data: &[f32]) -> Result<TensorProto, OnnxError> {
    let t = raw_f32(name, dims, data);
    validate::check_tensor(&t)?;
    Ok(t)
}

/// An int64 tensor named `name` with shape `dims`; errors if `data` does not fill the shape.
pub fn tensor_i64(name: &str, dims: &[i64], data: &[i64]) -> Result<TensorProto, OnnxError> {
    let t = raw_i64(name, dims, data);
    validate::check_tensor(&t)?;
    Ok(t)
}

/// A float32 tensor, unchecked (the builder checks at `build`).
pub(crate) fn raw_f32(name: &str, dims: &[i64], data: &[f32]) -> TensorProto {
    TensorProto {
        name: name.to_owned(),
        dims: dims.to_vec(),
        data_type: DataType::Float as i32,
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

/// An int64 tensor, unchecked (the builder checks at `build`).
pub(crate) fn raw_i64(name: &str, dims: &[i64], data: &[i64]) -> TensorProto {
    TensorProto {
        name: name.to_owned(),
        dims: dims.to_vec(),
        data_type: DataType::Int64 as i32,
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

impl TensorProto {
    /// The elements of a float32 tensor (from `raw_data` or `float_data`); `None` for other types.
    pub fn f32_values(&self) -> Option<Vec<f32>> {
        if self.data_type != DataType::Float as i32 {
            return None;
        }
        if self.raw_data.is_empty() {
            return Some(self.float_data.clone());
        }
        let chunks = self.raw_data.chunks_exact(4);
        if !chunks.remainder().is_empty() {
            return None;
        }
        Some(chunks.map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    }

    /// The elements of an int64 tensor (from `raw_data` or `int64_data`); `None` for other types.
    pub fn i64_values(&self) -> Option<Vec<i64>> {
        if self.data_type != DataType::Int64 as i32 {
            return None;
        }
        if self.raw_data.is_empty() {
            return Some(self.int64_data.clone());
        }
        let chunks = self.raw_data.chunks_exact(8);
        if !chunks.remainder().is_empty() {
            return None;
        }
        Some(chunks.map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])).collect())
    }
}
