//! A small writer of ONNX models: prost messages for the needed subset of `onnx.proto`
//! ([`proto`]), an ergonomic [`GraphBuilder`] with typed helpers for the operators vibe exports
//! (Conv, Gemm, MatMul, elementwise arithmetic and activations, Concat, Reshape, Flatten, ...),
//! and [`ModelBuilder`] / [`Model`] for versioning, metadata and bytes.
//!
//! The builder never panics on bad input: helpers record problems and [`GraphBuilder::build`]
//! (or [`ModelBuilder::build`]) returns them as an [`OnnxError`], after checking that every
//! initialiser's data matches its dims, every node input is defined before it is used, no value
//! is defined twice and every graph output is produced.
//!
//! ```
//! use vibe_shared::onnx::{Dim, ElemType, GraphBuilder};
//!
//! let mut g = GraphBuilder::new("policy");
//! let x = g.input("obs", ElemType::F32, &[Dim::param("batch"), Dim::Fixed(3)]);
//! let w = g.initializer_f32("w", &[2, 3], &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
//! let b = g.initializer_f32("b", &[2], &[0.0, 0.1]);
//! let h = g.gemm(&x, &w, Some(&b), true);
//! let y = g.tanh(&h);
//! g.rename(&y, "action");
//! g.output("action", ElemType::F32, &[Dim::param("batch"), Dim::Fixed(2)]);
//! let model = g.build(17, "vibe-trainer", &[("obs_dim", "3")]).unwrap();
//! let bytes = model.to_bytes();
//! assert_eq!(vibe_shared::onnx::Model::from_bytes(&bytes).unwrap(), model);
//! ```

#![warn(missing_docs)]

mod builder;
pub mod proto;
mod tensor;
mod validate;

#[cfg(test)]
mod tests;

use std::io;
use std::path::Path;

use prost::Message;

pub use builder::{Attr, AttrValue, Dim, ElemType, GraphBuilder};
pub use tensor::{tensor_f32, tensor_i64};

use proto::{ModelProto, OperatorSetIdProto, StringStringEntryProto};

/// The opset [`ModelBuilder`] uses unless told otherwise.
pub const DEFAULT_OPSET: i64 = 17;

/// A problem in a graph or model being built (or decoded).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OnnxError {
    /// An initialiser (or tensor attribute) whose element count does not match its dims.
    #[error("tensor `{name}`: dims {dims:?} need {expected} elements, the data holds {actual}")]
    TensorSize {
        /// Tensor name.
        name: String,
        /// Its declared dims.
        dims: Vec<i64>,
        /// Elements the dims call for.
        expected: u64,
        /// Elements the data holds.
        actual: u64,
    },
    /// A tensor or value shape with a negative (or overflowing) dimension.
    #[error("`{name}`: invalid dims {dims:?}")]
    InvalidDims {
        /// Tensor or value name.
        name: String,
        /// The offending dims.
        dims: Vec<i64>,
    },
    /// A tensor whose data cannot be checked or is stored twice.
    #[error("tensor `{name}`: {message}")]
    InvalidTensor {
        /// Tensor name.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// A node input that is neither a graph input, an initialiser nor an earlier node's output.
    #[error("node {node}: input `{input}` is not a graph input, an initialiser or an earlier node's output")]
    UnknownInput {
        /// The node (name or index, and op type).
        node: String,
        /// The undefined input name.
        input: String,
    },
    /// A value name defined twice (graph input, initialiser or node output).
    #[error("`{name}` is defined twice (as {first} and as {second})")]
    DuplicateName {
        /// The name.
        name: String,
        /// What defined it first.
        first: String,
        /// What defined it again.
        second: String,
    },
    /// A graph output that nothing produces.
    #[error("graph output `{0}` is never produced")]
    OutputNotProduced(String),
    /// A graph output declared twice.
    #[error("graph output `{0}` is declared twice")]
    DuplicateOutput(String),
    /// A required name left empty.
    #[error("empty name: {0}")]
    EmptyName(String),
    /// A graph input or output without a tensor type.
    #[error("`{0}` has no tensor type")]
    MissingType(String),
    /// A node given the same attribute twice.
    #[error("node {node}: attribute `{attribute}` given twice")]
    DuplicateAttribute {
        /// The node (name or index, and op type).
        node: String,
        /// The attribute name.
        attribute: String,
    },
    /// A helper called with arguments that cannot make a valid node.
    #[error("{op_type}: {message}")]
    InvalidArgument {
        /// The operator the helper emits.
        op_type: String,
        /// What is wrong.
        message: String,
    },
    /// `rename` of a value that is not defined, or to a name already in use.
    #[error("cannot rename `{from}` to `{to}`: {message}")]
    Rename {
        /// The current name.
        from: String,
        /// The wanted name.
        to: String,
        /// Why not.
        message: String,
    },
    /// An opset this writer has no IR version for.
    #[error("opset {0} is not supported (known: 1..=28)")]
    UnsupportedOpset(i64),
    /// A metadata key given twice (the ONNX checker rejects it).
    #[error("metadata key `{0}` is given twice")]
    DuplicateMetadataKey(String),
    /// A model without a graph.
    #[error("the model has no graph")]
    MissingGraph,
    /// Bytes that are not a protobuf `ModelProto`.
    #[error("decoding ONNX model: {0}")]
    Decode(#[from] prost::DecodeError),
}

/// The IR version that goes with an opset of the default domain (the onnx versioning table).
pub fn ir_version_for_opset(opset: i64) -> Option<i64> {
    Some(match opset {
        1..=8 => 3,
        9 => 4,
        10 => 5,
        11 => 6,
        12..=14 => 7,
        15..=18 => 8,
        19..=20 => 9,
        21..=22 => 10,
        23 => 11,
        24 => 12,
        25..=27 => 13,
        28 => 14,
        _ => return None,
    })
}

/// A validated ONNX model, ready to be written.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    proto: ModelProto,
}

impl Model {
    /// Wraps a message as is (no validation; see [`Model::validate`]).
    pub fn from_proto(proto: ModelProto) -> Self {
        Self { proto }
    }

    /// The underlying message.
    pub fn proto(&self) -> &ModelProto {
        &self.proto
    }

    /// The underlying message, by value.
    pub fn into_proto(self) -> ModelProto {
        self.proto
    }

    /// The protobuf encoding, i.e. the contents of a `.onnx` file.
    pub fn to_bytes(&self) -> Vec<u8> {
        self.proto.encode_to_vec()
    }

    /// Decodes a `.onnx` file's contents (fields outside the modelled subset are dropped).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, OnnxError> {
        Ok(Self { proto: ModelProto::decode(bytes)? })
    }

    /// Writes the model to `path` safely ([`crate::output::write_atomic`]: whole or not at all; a
    /// device or directory there is refused).
    pub fn write(&self, path: impl AsRef<Path>) -> io::Result<()> {
        crate::output::write_atomic(path.as_ref(), &self.to_bytes()).map_err(|e| io::Error::other(e.to_string()))
    }

    /// Runs the builder's checks (graph structure, tensor sizes, metadata keys) on this model.
    pub fn validate(&self) -> Result<(), OnnxError> {
        let graph = self.proto.graph.as_ref().ok_or(OnnxError::MissingGraph)?;
        validate::validate_graph(graph)?;
        validate::validate_metadata(&self.proto.metadata_props)
    }

    /// The opset version imported for the default domain, if any.
    pub fn opset(&self) -> Option<i64> {
        self.proto.opset_import.iter().find(|o| o.domain.is_empty() || o.domain == "ai.onnx").map(|o| o.version)
    }

    /// The value of a metadata key, if present.
    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.proto.metadata_props.iter().find(|e| e.key == key).map(|e| e.value.as_str())
    }
}

/// Wraps a [`GraphBuilder`] with model-level settings: opset, producer, metadata.
#[derive(Debug, Clone)]
pub struct ModelBuilder {
    graph: GraphBuilder,
    opset: i64,
    producer_name: String,
    producer_version: String,
    domain: String,
    model_version: i64,
    doc_string: String,
    metadata: Vec<(String, String)>,
}

impl ModelBuilder {
    /// Starts a model around `graph` with opset [`DEFAULT_OPSET`] and producer `vibe` (this crate's version).
    pub fn new(graph: GraphBuilder) -> Self {
        Self {
            graph,
            opset: DEFAULT_OPSET,
            producer_name: "vibe".to_owned(),
            producer_version: env!("CARGO_PKG_VERSION").to_owned(),
            domain: String::new(),
            model_version: 0,
            doc_string: String::new(),
            metadata: Vec::new(),
        }
    }

    /// Sets the opset of the default domain (the IR version follows from it).
    pub fn opset(mut self, opset: i64) -> Self {
        self.opset = opset;
        self
    }

    /// Sets the producer name and version.
    pub fn producer(mut self, name: impl Into<String>, version: impl Into<String>) -> Self {
        self.producer_name = name.into();
        self.producer_version = version.into();
        self
    }

    /// Sets the model domain (reverse-DNS, optional).
    pub fn domain(mut self, domain: impl Into<String>) -> Self {
        self.domain = domain.into();
        self
    }

    /// Sets the model version.
    pub fn model_version(mut self, version: i64) -> Self {
        self.model_version = version;
        self
    }

    /// Sets the model's description.
    pub fn doc_string(mut self, doc: impl Into<String>) -> Self {
        self.doc_string = doc.into();
        self
    }

    /// Adds one metadata entry (keys must be unique).
    pub fn metadata(mut self, key: impl Into<String>, value: impl Into<String>) -> Self {
        self.metadata.push((key.into(), value.into()));
        self
    }

    /// Checks the graph and settings and assembles the model.
    pub fn build(self) -> Result<Model, OnnxError> {
        let ir_version = ir_version_for_opset(self.opset).ok_or(OnnxError::UnsupportedOpset(self.opset))?;
        let graph = self.graph.finish()?;
        let metadata_props: Vec<StringStringEntryProto> =
            self.metadata.into_iter().map(|(key, value)| StringStringEntryProto { key, value }).collect();
        validate::validate_metadata(&metadata_props)?;
        Ok(Model {
            proto: ModelProto {
                ir_version,
                opset_import: vec![OperatorSetIdProto { domain: String::new(), version: self.opset }],
                producer_name: self.producer_name,
                producer_version: self.producer_version,
                domain: self.domain,
                model_version: self.model_version,
                doc_string: self.doc_string,
                graph: Some(graph),
                metadata_props,
            },
        })
    }
}
