//! Hand-written prost messages for the subset of `onnx.proto` the writer needs.
//!
//! Field numbers were checked against the `onnx.proto` shipped with onnx 1.23.2. The upstream
//! file is proto2 with `optional` scalars whose defaults are all zero or empty, so the proto3-style
//! encoding prost uses (default values left out) reads back identically. Repeated numeric fields
//! are written packed; protobuf readers accept packed and unpacked encodings alike, and prost
//! reads both. Messages and fields left out here (sparse tensors, functions, training info,
//! subgraph attributes, ...) are skipped when decoding.

/// A whole model: the graph plus versioning and metadata (`onnx.ModelProto`).
#[derive(Clone, PartialEq, prost::Message)]
pub struct ModelProto {
    /// IR version of the file format (see [`super::ir_version_for_opset`]).
    #[prost(int64, tag = "1")]
    pub ir_version: i64,
    /// The operator sets the graph uses; the default domain is `""`.
    #[prost(message, repeated, tag = "8")]
    pub opset_import: Vec<OperatorSetIdProto>,
    /// Name of the tool that wrote the model.
    #[prost(string, tag = "2")]
    pub producer_name: String,
    /// Version of the tool that wrote the model.
    #[prost(string, tag = "3")]
    pub producer_version: String,
    /// Reverse-DNS namespace of the model, often empty.
    #[prost(string, tag = "4")]
    pub domain: String,
    /// Version of the model itself.
    #[prost(int64, tag = "5")]
    pub model_version: i64,
    /// Human-readable description.
    #[prost(string, tag = "6")]
    pub doc_string: String,
    /// The computation graph.
    #[prost(message, optional, tag = "7")]
    pub graph: Option<GraphProto>,
    /// Free-form key/value metadata (keys must be unique).
    #[prost(message, repeated, tag = "14")]
    pub metadata_props: Vec<StringStringEntryProto>,
}

/// One imported operator set (`onnx.OperatorSetIdProto`).
#[derive(Clone, PartialEq, prost::Message)]
pub struct OperatorSetIdProto {
    /// Operator domain; `""` (or `"ai.onnx"`) is the default ONNX domain.
    #[prost(string, tag = "1")]
    pub domain: String,
    /// Opset version of that domain.
    #[prost(int64, tag = "2")]
    pub version: i64,
}

/// A key/value string pair (`onnx.StringStringEntryProto`).
#[derive(Clone, PartialEq, prost::Message)]
pub struct StringStringEntryProto {
    /// The key.
    #[prost(string, tag = "1")]
    pub key: String,
    /// The value.
    #[prost(string, tag = "2")]
    pub value: String,
}

/// A computation graph: nodes in topological order, initialisers, inputs and outputs.
#[derive(Clone, PartialEq, prost::Message)]
pub struct GraphProto {
    /// The nodes, each consuming only values defined before it.
    #[prost(message, repeated, tag = "1")]
    pub node: Vec<NodeProto>,
    /// Graph name (the ONNX checker requires it non-empty).
    #[prost(string, tag = "2")]
    pub name: String,
    /// Constant tensors (weights), referenced by name.
    #[prost(message, repeated, tag = "5")]
    pub initializer: Vec<TensorProto>,
    /// Human-readable description.
    #[prost(string, tag = "10")]
    pub doc_string: String,
    /// The graph inputs, with types.
    #[prost(message, repeated, tag = "11")]
    pub input: Vec<ValueInfoProto>,
    /// The graph outputs, with types.
    #[prost(message, repeated, tag = "12")]
    pub output: Vec<ValueInfoProto>,
    /// Optional types of intermediate values.
    #[prost(message, repeated, tag = "13")]
    pub value_info: Vec<ValueInfoProto>,
}

/// One operator application (`onnx.NodeProto`).
#[derive(Clone, PartialEq, prost::Message)]
pub struct NodeProto {
    /// Names of the consumed values; `""` marks an omitted optional input.
    #[prost(string, repeated, tag = "1")]
    pub input: Vec<String>,
    /// Names of the produced values; `""` marks an omitted optional output.
    #[prost(string, repeated, tag = "2")]
    pub output: Vec<String>,
    /// Node name (optional, for diagnostics).
    #[prost(string, tag = "3")]
    pub name: String,
    /// Operator name, e.g. `Conv`.
    #[prost(string, tag = "4")]
    pub op_type: String,
    /// The operator's attributes.
    #[prost(message, repeated, tag = "5")]
    pub attribute: Vec<AttributeProto>,
    /// Human-readable description.
    #[prost(string, tag = "6")]
    pub doc_string: String,
    /// Operator domain; `""` is the default ONNX domain.
    #[prost(string, tag = "7")]
    pub domain: String,
}

/// A named attribute of a node (`onnx.AttributeProto`); `type` says which value field is used.
#[derive(Clone, PartialEq, prost::Message)]
pub struct AttributeProto {
    /// Attribute name, e.g. `kernel_shape`.
    #[prost(string, tag = "1")]
    pub name: String,
    /// Value when `type` is `FLOAT`.
    #[prost(float, tag = "2")]
    pub f: f32,
    /// Value when `type` is `INT`.
    #[prost(int64, tag = "3")]
    pub i: i64,
    /// Value (UTF-8) when `type` is `STRING`.
    #[prost(bytes = "vec", tag = "4")]
    pub s: Vec<u8>,
    /// Value when `type` is `TENSOR`.
    #[prost(message, optional, tag = "5")]
    pub t: Option<TensorProto>,
    /// Values when `type` is `FLOATS`.
    #[prost(float, repeated, tag = "7")]
    pub floats: Vec<f32>,
    /// Values when `type` is `INTS`.
    #[prost(int64, repeated, tag = "8")]
    pub ints: Vec<i64>,
    /// Values (UTF-8) when `type` is `STRINGS`.
    #[prost(bytes = "vec", repeated, tag = "9")]
    pub strings: Vec<Vec<u8>>,
    /// Human-readable description.
    #[prost(string, tag = "13")]
    pub doc_string: String,
    /// Which value field is in use ([`attribute_proto::AttributeType`]).
    #[prost(enumeration = "attribute_proto::AttributeType", tag = "20")]
    pub r#type: i32,
}

/// Nested types of [`AttributeProto`].
pub mod attribute_proto {
    /// The kind of value an attribute holds (`onnx.AttributeProto.AttributeType`).
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, prost::Enumeration)]
    #[repr(i32)]
    pub enum AttributeType {
        /// Not set.
        Undefined = 0,
        /// One float in `f`.
        Float = 1,
        /// One integer in `i`.
        Int = 2,
        /// One string in `s`.
        String = 3,
        /// One tensor in `t`.
        Tensor = 4,
        /// A subgraph (not supported by this writer).
        Graph = 5,
        /// Floats in `floats`.
        Floats = 6,
        /// Integers in `ints`.
        Ints = 7,
        /// Strings in `strings`.
        Strings = 8,
        /// Tensors (not supported by this writer).
        Tensors = 9,
        /// Subgraphs (not supported by this writer).
        Graphs = 10,
    }
}

/// A tensor value, used for initialisers and tensor attributes (`onnx.TensorProto`).
#[derive(Clone, PartialEq, prost::Message)]
pub struct TensorProto {
    /// The shape; empty for a scalar.
    #[prost(int64, repeated, tag = "1")]
    pub dims: Vec<i64>,
    /// Element type ([`tensor_proto::DataType`] as `i32`).
    #[prost(int32, tag = "2")]
    pub data_type: i32,
    /// Elements of a `FLOAT` tensor, unless `raw_data` is used.
    #[prost(float, repeated, packed = "true", tag = "4")]
    pub float_data: Vec<f32>,
    /// Elements of `INT32`, `INT16`, `INT8`, `UINT16`, `UINT8`, `BOOL`, `FLOAT16` tensors, unless `raw_data` is used.
    #[prost(int32, repeated, packed = "true", tag = "5")]
    pub int32_data: Vec<i32>,
    /// Elements of an `INT64` tensor, unless `raw_data` is used.
    #[prost(int64, repeated, packed = "true", tag = "7")]
    pub int64_data: Vec<i64>,
    /// Tensor name (the value name for an initialiser).
    #[prost(string, tag = "8")]
    pub name: String,
    /// Elements as little-endian bytes, row-major; excludes the typed fields.
    #[prost(bytes = "vec", tag = "9")]
    pub raw_data: Vec<u8>,
    /// Elements of a `DOUBLE` tensor, unless `raw_data` is used.
    #[prost(double, repeated, packed = "true", tag = "10")]
    pub double_data: Vec<f64>,
    /// Human-readable description.
    #[prost(string, tag = "12")]
    pub doc_string: String,
}

/// Nested types of [`TensorProto`].
pub mod tensor_proto {
    /// Element types (`onnx.TensorProto.DataType`), the ones this crate may meet.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, prost::Enumeration)]
    #[repr(i32)]
    pub enum DataType {
        /// Not set.
        Undefined = 0,
        /// 32-bit float.
        Float = 1,
        /// Unsigned 8-bit integer.
        Uint8 = 2,
        /// Signed 8-bit integer.
        Int8 = 3,
        /// Unsigned 16-bit integer.
        Uint16 = 4,
        /// Signed 16-bit integer.
        Int16 = 5,
        /// Signed 32-bit integer.
        Int32 = 6,
        /// Signed 64-bit integer.
        Int64 = 7,
        /// Byte string.
        String = 8,
        /// Boolean.
        Bool = 9,
        /// IEEE half-precision float.
        Float16 = 10,
        /// 64-bit float.
        Double = 11,
        /// Unsigned 32-bit integer.
        Uint32 = 12,
        /// Unsigned 64-bit integer.
        Uint64 = 13,
    }
}

/// Name and type of a graph input, output or intermediate value (`onnx.ValueInfoProto`).
#[derive(Clone, PartialEq, prost::Message)]
pub struct ValueInfoProto {
    /// Value name.
    #[prost(string, tag = "1")]
    pub name: String,
    /// Value type.
    #[prost(message, optional, tag = "2")]
    pub r#type: Option<TypeProto>,
    /// Human-readable description.
    #[prost(string, tag = "3")]
    pub doc_string: String,
}

/// The type of a value; only tensor types are modelled (`onnx.TypeProto`).
#[derive(Clone, PartialEq, prost::Message)]
pub struct TypeProto {
    /// Which kind of type this is.
    #[prost(oneof = "type_proto::Value", tags = "1")]
    pub value: Option<type_proto::Value>,
}

/// Nested types of [`TypeProto`].
pub mod type_proto {
    /// A tensor type: element type and (optionally) shape (`onnx.TypeProto.Tensor`).
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct Tensor {
        /// Element type ([`super::tensor_proto::DataType`] as `i32`).
        #[prost(int32, tag = "1")]
        pub elem_type: i32,
        /// The shape; `None` means the rank is unknown.
        #[prost(message, optional, tag = "2")]
        pub shape: Option<super::TensorShapeProto>,
    }

    /// The `value` oneof of [`super::TypeProto`].
    #[derive(Clone, PartialEq, prost::Oneof)]
    pub enum Value {
        /// A dense tensor type.
        #[prost(message, tag = "1")]
        TensorType(Tensor),
    }
}

/// A tensor shape: one entry per axis (`onnx.TensorShapeProto`).
#[derive(Clone, PartialEq, prost::Message)]
pub struct TensorShapeProto {
    /// The axes, outermost first.
    #[prost(message, repeated, tag = "1")]
    pub dim: Vec<tensor_shape_proto::Dimension>,
}

/// Nested types of [`TensorShapeProto`].
pub mod tensor_shape_proto {
    /// One axis: a fixed size, a symbolic name, or unknown (`onnx.TensorShapeProto.Dimension`).
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct Dimension {
        /// The size; `None` means unknown.
        #[prost(oneof = "dimension::Value", tags = "1, 2")]
        pub value: Option<dimension::Value>,
    }

    /// Nested types of [`Dimension`].
    pub mod dimension {
        /// The `value` oneof of [`super::Dimension`].
        #[derive(Clone, PartialEq, prost::Oneof)]
        pub enum Value {
            /// A fixed size.
            #[prost(int64, tag = "1")]
            DimValue(i64),
            /// A symbolic size such as `batch`.
            #[prost(string, tag = "2")]
            DimParam(String),
        }
    }
}
