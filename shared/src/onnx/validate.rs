//! Structural checks on a graph: tensor sizes, definition before use, single definition,
//! produced outputs. Stricter than ONNX in one respect: a name may not be both a graph input
//! and an initialiser.

use std::collections::{HashMap, HashSet};

use super::proto::attribute_proto::AttributeType;
use super::proto::tensor_proto::DataType;
use super::proto::tensor_shape_proto::dimension;
use super::proto::type_proto;
use super::proto::{GraphProto, NodeProto, StringStringEntryProto, TensorProto, ValueInfoProto};
use super::OnnxError;

/// Checks that a tensor's data matches its dims and data type.
pub(crate) fn check_tensor(t: &TensorProto) -> Result<(), OnnxError> {
    let invalid_dims = || OnnxError::InvalidDims { name: t.name.clone(), dims: t.dims.clone() };
    let mut expected: u64 = 1;
    for &d in &t.dims {
        let d = u64::try_from(d).map_err(|_| invalid_dims())?;
        expected = expected.checked_mul(d).ok_or_else(invalid_dims)?;
    }
    let invalid = |message: String| OnnxError::InvalidTensor { name: t.name.clone(), message };
    let data_type =
        DataType::try_from(t.data_type).map_err(|_| invalid(format!("unknown data type {}", t.data_type)))?;
    let (elem_size, typed_len): (usize, Option<usize>) = match data_type {
        DataType::Float => (4, Some(t.float_data.len())),
        DataType::Int64 => (8, Some(t.int64_data.len())),
        DataType::Double => (8, Some(t.double_data.len())),
        DataType::Int32 => (4, Some(t.int32_data.len())),
        DataType::Uint32 => (4, None),
        DataType::Int16 | DataType::Uint16 | DataType::Float16 => (2, Some(t.int32_data.len())),
        DataType::Int8 | DataType::Uint8 | DataType::Bool => (1, Some(t.int32_data.len())),
        DataType::Uint64 => (8, None),
        DataType::String | DataType::Undefined => {
            return Err(invalid(format!("data type {data_type:?} is not supported")))
        }
    };
    if typed_len.is_none() && t.raw_data.is_empty() && expected > 0 {
        return Err(invalid(format!("{data_type:?} data outside raw_data is not modelled")));
    }
    let typed_len = typed_len.unwrap_or(0);
    let actual = if t.raw_data.is_empty() {
        typed_len
    } else {
        if typed_len != 0 {
            return Err(invalid("data stored both in raw_data and in a typed field".to_owned()));
        }
        if t.raw_data.len() % elem_size != 0 {
            return Err(invalid(format!(
                "raw_data holds {} bytes, not a multiple of the element size {elem_size}",
                t.raw_data.len()
            )));
        }
        t.raw_data.len() / elem_size
    };
    let actual = actual as u64;
    if actual != expected {
        return Err(OnnxError::TensorSize { name: t.name.clone(), dims: t.dims.clone(), expected, actual });
    }
    Ok(())
}

/// Checks that a graph input or output has a tensor type with a valid shape.
fn check_value_info(v: &ValueInfoProto) -> Result<(), OnnxError> {
    let Some(type_proto::Value::TensorType(tensor)) = v.r#type.as_ref().and_then(|t| t.value.as_ref()) else {
        return Err(OnnxError::MissingType(v.name.clone()));
    };
    if tensor.elem_type == DataType::Undefined as i32 {
        return Err(OnnxError::MissingType(v.name.clone()));
    }
    if let Some(shape) = &tensor.shape {
        if shape.dim.iter().any(|d| matches!(d.value, Some(dimension::Value::DimValue(n)) if n < 0)) {
            let dims = shape
                .dim
                .iter()
                .map(|d| match d.value {
                    Some(dimension::Value::DimValue(n)) => n,
                    _ => -1,
                })
                .collect();
            return Err(OnnxError::InvalidDims { name: v.name.clone(), dims });
        }
    }
    Ok(())
}

/// How a node is named in error messages: its name, or its index, plus the op type.
fn node_label(index: usize, node: &NodeProto) -> String {
    if node.name.is_empty() {
        format!("#{index} ({})", node.op_type)
    } else {
        format!("`{}` ({})", node.name, node.op_type)
    }
}

/// Records `name` as defined by `what`, or reports who defined it first.
fn define(defined: &mut HashMap<String, String>, name: &str, what: String) -> Result<(), OnnxError> {
    if let Some(first) = defined.get(name) {
        return Err(OnnxError::DuplicateName { name: name.to_owned(), first: first.clone(), second: what });
    }
    defined.insert(name.to_owned(), what);
    Ok(())
}

/// Runs every structural check on a graph.
pub(crate) fn validate_graph(g: &GraphProto) -> Result<(), OnnxError> {
    if g.name.is_empty() {
        return Err(OnnxError::EmptyName("graph name".to_owned()));
    }
    let mut defined: HashMap<String, String> = HashMap::new();
    for (i, input) in g.input.iter().enumerate() {
        if input.name.is_empty() {
            return Err(OnnxError::EmptyName(format!("graph input #{i}")));
        }
        check_value_info(input)?;
        define(&mut defined, &input.name, "graph input".to_owned())?;
    }
    for (i, init) in g.initializer.iter().enumerate() {
        if init.name.is_empty() {
            return Err(OnnxError::EmptyName(format!("initialiser #{i}")));
        }
        check_tensor(init)?;
        define(&mut defined, &init.name, "initialiser".to_owned())?;
    }
    for (i, node) in g.node.iter().enumerate() {
        if node.op_type.is_empty() {
            return Err(OnnxError::EmptyName(format!("op_type of node #{i}")));
        }
        let label = node_label(i, node);
        let mut attribute_names = HashSet::new();
        for a in &node.attribute {
            if a.name.is_empty() {
                return Err(OnnxError::EmptyName(format!("attribute name in node {label}")));
            }
            if !attribute_names.insert(a.name.as_str()) {
                return Err(OnnxError::DuplicateAttribute { node: label, attribute: a.name.clone() });
            }
            if a.r#type == AttributeType::Tensor as i32 {
                if let Some(t) = &a.t {
                    check_tensor(t)?;
                }
            }
        }
        for input in node.input.iter().filter(|n| !n.is_empty()) {
            if !defined.contains_key(input) {
                return Err(OnnxError::UnknownInput { node: label, input: input.clone() });
            }
        }
        for output in node.output.iter().filter(|n| !n.is_empty()) {
            define(&mut defined, output, format!("output of node {label}"))?;
        }
    }
    let mut outputs = HashSet::new();
    for (i, output) in g.output.iter().enumerate() {
        if output.name.is_empty() {
            return Err(OnnxError::EmptyName(format!("graph output #{i}")));
        }
        if !outputs.insert(output.name.as_str()) {
            return Err(OnnxError::DuplicateOutput(output.name.clone()));
        }
        check_value_info(output)?;
        if !defined.contains_key(&output.name) {
            return Err(OnnxError::OutputNotProduced(output.name.clone()));
        }
    }
    Ok(())
}

/// Checks that metadata keys are unique.
pub(crate) fn validate_metadata(entries: &[StringStringEntryProto]) -> Result<(), OnnxError> {
    let mut keys = HashSet::new();
    for e in entries {
        if !keys.insert(e.key.as_str()) {
            return Err(OnnxError::DuplicateMetadataKey(e.key.clone()));
        }
    }
    Ok(())
}
