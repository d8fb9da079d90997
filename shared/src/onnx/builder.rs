//! [`GraphBuilder`]: graph inputs, outputs, initialisers and nodes, with typed helpers that pick
//! fresh output names. Problems are collected and returned by `build`, never panicked on.

use std::collections::HashSet;

use super::proto::attribute_proto::AttributeType;
use super::proto::tensor_proto::DataType;
use super::proto::tensor_shape_proto::{dimension, Dimension};
use super::proto::{
    type_proto, AttributeProto, GraphProto, NodeProto, TensorProto, TensorShapeProto, TypeProto, ValueInfoProto,
};
use super::{tensor, validate, Model, ModelBuilder, OnnxError};

/// Element type of a graph input or output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ElemType {
    /// 32-bit float.
    F32,
    /// 64-bit float.
    F64,
    /// Signed 32-bit integer.
    I32,
    /// Signed 64-bit integer.
    I64,
    /// Unsigned 8-bit integer (e.g. image bytes).
    U8,
    /// Boolean.
    Bool,
}

impl ElemType {
    /// The ONNX data type of this element type.
    pub fn data_type(self) -> DataType {
        match self {
            ElemType::F32 => DataType::Float,
            ElemType::F64 => DataType::Double,
            ElemType::I32 => DataType::Int32,
            ElemType::I64 => DataType::Int64,
            ElemType::U8 => DataType::Uint8,
            ElemType::Bool => DataType::Bool,
        }
    }
}

/// One axis of a graph input or output shape.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Dim {
    /// A fixed size.
    Fixed(i64),
    /// A symbolic size, e.g. `batch`.
    Param(String),
}

impl Dim {
    /// A symbolic size named `name`.
    pub fn param(name: impl Into<String>) -> Self {
        Dim::Param(name.into())
    }

    /// This axis as an ONNX shape entry.
    fn to_proto(&self) -> Dimension {
        let value = match self {
            Dim::Fixed(n) => dimension::Value::DimValue(*n),
            Dim::Param(p) => dimension::Value::DimParam(p.clone()),
        };
        Dimension { value: Some(value) }
    }
}

impl From<i64> for Dim {
    /// A fixed size.
    fn from(n: i64) -> Self {
        Dim::Fixed(n)
    }
}

impl From<&str> for Dim {
    /// A symbolic size.
    fn from(name: &str) -> Self {
        Dim::Param(name.to_owned())
    }
}

/// The value of a node attribute.
#[derive(Debug, Clone, PartialEq)]
pub enum AttrValue {
    /// One float.
    Float(f32),
    /// One integer.
    Int(i64),
    /// One string.
    String(String),
    /// One tensor.
    Tensor(Box<TensorProto>),
    /// A list of floats.
    Floats(Vec<f32>),
    /// A list of integers.
    Ints(Vec<i64>),
    /// A list of strings.
    Strings(Vec<String>),
}

/// A named node attribute, e.g. `Attr::int("axis", 1)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Attr {
    /// Attribute name.
    pub name: String,
    /// Attribute value.
    pub value: AttrValue,
}

impl Attr {
    /// A float attribute.
    pub fn float(name: &str, v: f32) -> Self {
        Self { name: name.to_owned(), value: AttrValue::Float(v) }
    }

    /// An integer attribute.
    pub fn int(name: &str, v: i64) -> Self {
        Self { name: name.to_owned(), value: AttrValue::Int(v) }
    }

    /// A string attribute.
    pub fn string(name: &str, v: &str) -> Self {
        Self { name: name.to_owned(), value: AttrValue::String(v.to_owned()) }
    }

    /// A tensor attribute (e.g. `value` of `Constant`).
    pub fn tensor(name: &str, t: TensorProto) -> Self {
        Self { name: name.to_owned(), value: AttrValue::Tensor(Box::new(t)) }
    }

    /// A float-list attribute.
    pub fn floats(name: &str, v: &[f32]) -> Self {
        Self { name: name.to_owned(), value: AttrValue::Floats(v.to_vec()) }
    }

    /// An integer-list attribute.
    pub fn ints(name: &str, v: &[i64]) -> Self {
        Self { name: name.to_owned(), value: AttrValue::Ints(v.to_vec()) }
    }

    /// A string-list attribute.
    pub fn strings(name: &str, v: &[&str]) -> Self {
        Self { name: name.to_owned(), value: AttrValue::Strings(v.iter().map(|s| (*s).to_owned()).collect()) }
    }
}

impl From<Attr> for AttributeProto {
    /// The attribute as an ONNX message, `type` set to match the value.
    fn from(a: Attr) -> Self {
        let mut p = AttributeProto { name: a.name, ..Default::default() };
        let kind = match a.value {
            AttrValue::Float(v) => {
                p.f = v;
                AttributeType::Float
            }
            AttrValue::Int(v) => {
                p.i = v;
                AttributeType::Int
            }
            AttrValue::String(v) => {
                p.s = v.into_bytes();
                AttributeType::String
            }
            AttrValue::Tensor(t) => {
                p.t = Some(*t);
                AttributeType::Tensor
            }
            AttrValue::Floats(v) => {
                p.floats = v;
                AttributeType::Floats
            }
            AttrValue::Ints(v) => {
                p.ints = v;
                AttributeType::Ints
            }
            AttrValue::Strings(v) => {
                p.strings = v.into_iter().map(String::into_bytes).collect();
                AttributeType::Strings
            }
        };
        p.r#type = kind as i32;
        p
    }
}

/// A typed value description for graph inputs and outputs.
fn value_info(name: &str, elem: ElemType, dims: &[Dim]) -> ValueInfoProto {
    ValueInfoProto {
        name: name.to_owned(),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: elem.data_type() as i32,
                shape: Some(TensorShapeProto { dim: dims.iter().map(Dim::to_proto).collect() }),
            })),
        }),
        doc_string: String::new(),
    }
}

/// Builds one ONNX graph; helpers return the names of the values they produce.
#[derive(Debug, Clone)]
pub struct GraphBuilder {
    graph: GraphProto,
    /// Every value name defined so far (inputs, initialisers, node outputs, renamed-away names).
    used: HashSet<String>,
    /// Declared graph output names, which fresh names avoid too.
    reserved: HashSet<String>,
    counter: usize,
    errors: Vec<OnnxError>,
}

impl GraphBuilder {
    /// An empty graph called `name` (the ONNX checker wants it non-empty).
    pub fn new(name: &str) -> Self {
        Self {
            graph: GraphProto { name: name.to_owned(), ..Default::default() },
            used: HashSet::new(),
            reserved: HashSet::new(),
            counter: 0,
            errors: Vec::new(),
        }
    }

    /// Sets the graph's description.
    pub fn doc_string(&mut self, doc: &str) {
        self.graph.doc_string = doc.to_owned();
    }

    /// The graph as built so far (unchecked).
    pub fn graph(&self) -> &GraphProto {
        &self.graph
    }

    /// Declares a graph input and returns its name.
    pub fn input(&mut self, name: &str, elem: ElemType, dims: &[Dim]) -> String {
        self.graph.input.push(value_info(name, elem, dims));
        self.used.insert(name.to_owned());
        name.to_owned()
    }

    /// Declares a graph output; some input, initialiser or node must produce `name` by `build`.
    pub fn output(&mut self, name: &str, elem: ElemType, dims: &[Dim]) {
        self.graph.output.push(value_info(name, elem, dims));
        self.reserved.insert(name.to_owned());
    }

    /// Adds a float32 initialiser (row-major `data`) and returns its name.
    pub fn initializer_f32(&mut self, name: &str, dims: &[i64], data: &[f32]) -> String {
        self.initializer(tensor::raw_f32(name, dims, data))
    }

    /// Adds an int64 initialiser (row-major `data`) and returns its name.
    pub fn initializer_i64(&mut self, name: &str, dims: &[i64], data: &[i64]) -> String {
        self.initializer(tensor::raw_i64(name, dims, data))
    }

    /// Adds any tensor as an initialiser under its own name and returns that name.
    pub fn initializer(&mut self, t: TensorProto) -> String {
        let name = t.name.clone();
        self.used.insert(name.clone());
        self.graph.initializer.push(t);
        name
    }

    /// A value name not used so far, `{stem}_{n}`.
    pub fn fresh_name(&mut self, stem: &str) -> String {
        loop {
            let name = format!("{stem}_{}", self.counter);
            self.counter += 1;
            if !self.used.contains(&name) && !self.reserved.contains(&name) {
                self.used.insert(name.clone());
                return name;
            }
        }
    }

    /// Appends a node of any operator (default domain) with the given value names and attributes.
    pub fn node(
        &mut self,
        op_type: &str,
        inputs: &[&str],
        outputs: &[&str],
        attributes: impl IntoIterator<Item = Attr>,
    ) {
        let node = NodeProto {
            input: inputs.iter().map(|s| (*s).to_owned()).collect(),
            output: outputs.iter().map(|s| (*s).to_owned()).collect(),
            name: format!("{op_type}_{}", self.graph.node.len()),
            op_type: op_type.to_owned(),
            attribute: attributes.into_iter().map(AttributeProto::from).collect(),
            ..Default::default()
        };
        self.used.extend(node.output.iter().filter(|s| !s.is_empty()).cloned());
        self.graph.node.push(node);
    }

    /// Renames a defined value (graph input, initialiser or node output) and every use of it,
    /// e.g. to give a helper's output the graph output's name.
    pub fn rename(&mut self, from: &str, to: &str) {
        let g = &self.graph;
        let defined = g.input.iter().any(|v| v.name == from)
            || g.initializer.iter().any(|t| t.name == from)
            || g.node.iter().any(|n| n.output.iter().any(|o| o == from));
        let problem = if to.is_empty() {
            Some("the new name is empty")
        } else if !defined {
            Some("no graph input, initialiser or node output has that name")
        } else if from != to && self.used.contains(to) {
            Some("the new name is already in use")
        } else {
            None
        };
        if let Some(message) = problem {
            self.errors.push(OnnxError::Rename {
                from: from.to_owned(),
                to: to.to_owned(),
                message: message.to_owned(),
            });
            return;
        }
        let swap = |s: &mut String| {
            if s == from {
                *s = to.to_owned();
            }
        };
        let g = &mut self.graph;
        g.input.iter_mut().for_each(|v| swap(&mut v.name));
        g.output.iter_mut().for_each(|v| swap(&mut v.name));
        g.initializer.iter_mut().for_each(|t| swap(&mut t.name));
        for n in &mut g.node {
            n.input.iter_mut().for_each(swap);
            n.output.iter_mut().for_each(swap);
        }
        self.used.insert(to.to_owned());
    }

    /// Records a bad helper argument, reported by `build`.
    fn invalid(&mut self, op_type: &str, message: String) {
        self.errors.push(OnnxError::InvalidArgument { op_type: op_type.to_owned(), message });
    }

    /// Appends a one-output node with a fresh output name and returns that name.
    fn emit(&mut self, op_type: &str, inputs: &[&str], attributes: Vec<Attr>) -> String {
        let out = self.fresh_name(&op_type.to_lowercase());
        self.node(op_type, inputs, &[&out], attributes);
        out
    }

    /// Checks kernel/strides/pads lengths for Conv and pooling and builds their attributes.
    fn window_attrs(&mut self, op_type: &str, kernel: &[i64], strides: &[i64], pads: &[i64]) -> Vec<Attr> {
        let rank = kernel.len();
        if rank == 0 {
            self.invalid(op_type, "kernel shape is empty".to_owned());
        }
        if !strides.is_empty() && strides.len() != rank {
            self.invalid(op_type, format!("{} strides for a {rank}-d kernel", strides.len()));
        }
        if !pads.is_empty() && pads.len() != 2 * rank {
            self.invalid(op_type, format!("{} pads for a {rank}-d kernel (need begins then ends)", pads.len()));
        }
        if kernel.iter().chain(strides).any(|&v| v < 1) || pads.iter().any(|&v| v < 0) {
            self.invalid(op_type, format!("kernel {kernel:?}, strides {strides:?}, pads {pads:?} out of range"));
        }
        let mut attrs = vec![Attr::ints("kernel_shape", kernel)];
        if !strides.is_empty() {
            attrs.push(Attr::ints("strides", strides));
        }
        if !pads.is_empty() {
            attrs.push(Attr::ints("pads", pads));
        }
        attrs
    }

    /// `Conv` of `x` (N×C×spatial) with weights `w` (M×C×kernel) and optional bias `b` (M);
    /// empty `strides`/`pads` mean ONNX defaults (1 and 0); `pads` lists all begins then all ends.
    pub fn conv(&mut self, x: &str, w: &str, b: Option<&str>, kernel: &[i64], strides: &[i64], pads: &[i64]) -> String {
        let attrs = self.window_attrs("Conv", kernel, strides, pads);
        match b {
            Some(b) => self.emit("Conv", &[x, w, b], attrs),
            None => self.emit("Conv", &[x, w], attrs),
        }
    }

    /// `Gemm`: `a · b (+ c)`, with `b` transposed when `trans_b` (PyTorch Linear weights are M×K).
    pub fn gemm(&mut self, a: &str, b: &str, c: Option<&str>, trans_b: bool) -> String {
        let attrs = vec![Attr::int("transB", i64::from(trans_b))];
        match c {
            Some(c) => self.emit("Gemm", &[a, b, c], attrs),
            None => self.emit("Gemm", &[a, b], attrs),
        }
    }

    /// `MatMul` (numpy semantics, broadcasting batch axes).
    pub fn matmul(&mut self, a: &str, b: &str) -> String {
        self.emit("MatMul", &[a, b], vec![])
    }

    /// `Add` (broadcasting).
    pub fn add(&mut self, a: &str, b: &str) -> String {
        self.emit("Add", &[a, b], vec![])
    }

    /// `Sub` (broadcasting).
    pub fn sub(&mut self, a: &str, b: &str) -> String {
        self.emit("Sub", &[a, b], vec![])
    }

    /// `Mul` (broadcasting).
    pub fn mul(&mut self, a: &str, b: &str) -> String {
        self.emit("Mul", &[a, b], vec![])
    }

    /// `Div` (broadcasting).
    pub fn div(&mut self, a: &str, b: &str) -> String {
        self.emit("Div", &[a, b], vec![])
    }

    /// `Relu`.
    pub fn relu(&mut self, x: &str) -> String {
        self.emit("Relu", &[x], vec![])
    }

    /// `LeakyRelu` with slope `alpha` for negative inputs.
    pub fn leaky_relu(&mut self, x: &str, alpha: f32) -> String {
        self.emit("LeakyRelu", &[x], vec![Attr::float("alpha", alpha)])
    }

    /// `Tanh`.
    pub fn tanh(&mut self, x: &str) -> String {
        self.emit("Tanh", &[x], vec![])
    }

    /// `Sigmoid`.
    pub fn sigmoid(&mut self, x: &str) -> String {
        self.emit("Sigmoid", &[x], vec![])
    }

    /// `Exp`.
    pub fn exp(&mut self, x: &str) -> String {
        self.emit("Exp", &[x], vec![])
    }

    /// `Softplus`: `ln(1 + eˣ)`.
    pub fn softplus(&mut self, x: &str) -> String {
        self.emit("Softplus", &[x], vec![])
    }

    /// `Identity`.
    pub fn identity(&mut self, x: &str) -> String {
        self.emit("Identity", &[x], vec![])
    }

    /// `Softmax` along `axis`.
    pub fn softmax(&mut self, x: &str, axis: i64) -> String {
        self.emit("Softmax", &[x], vec![Attr::int("axis", axis)])
    }

    /// `Concat` of `inputs` along `axis` (at least one input).
    pub fn concat(&mut self, inputs: &[&str], axis: i64) -> String {
        if inputs.is_empty() {
            self.invalid("Concat", "no inputs".to_owned());
        }
        self.emit("Concat", inputs, vec![Attr::int("axis", axis)])
    }

    /// `Reshape` of `x` to `shape` (stored as an int64 initialiser; `0` copies, one `-1` infers).
    pub fn reshape(&mut self, x: &str, shape: &[i64]) -> String {
        if shape.iter().any(|&d| d < -1) || shape.iter().filter(|&&d| d == -1).count() > 1 {
            self.invalid("Reshape", format!("shape {shape:?}: sizes must be >= -1 with at most one -1"));
        }
        let shape_name = self.fresh_name("shape");
        self.initializer_i64(&shape_name, &[shape.len() as i64], shape);
        self.emit("Reshape", &[x, &shape_name], vec![])
    }

    /// `Flatten` of `x` to 2-d: axes before `axis` form the rows, the rest the columns.
    pub fn flatten(&mut self, x: &str, axis: i64) -> String {
        self.emit("Flatten", &[x], vec![Attr::int("axis", axis)])
    }

    /// `Transpose` by `perm` (empty `perm` reverses the axes).
    pub fn transpose(&mut self, x: &str, perm: &[i64]) -> String {
        let attrs = if perm.is_empty() { vec![] } else { vec![Attr::ints("perm", perm)] };
        self.emit("Transpose", &[x], attrs)
    }

    /// `MaxPool` with the given window; empty `strides`/`pads` mean ONNX defaults.
    pub fn max_pool(&mut self, x: &str, kernel: &[i64], strides: &[i64], pads: &[i64]) -> String {
        let attrs = self.window_attrs("MaxPool", kernel, strides, pads);
        self.emit("MaxPool", &[x], attrs)
    }

    /// `GlobalAveragePool`: mean over all spatial axes (N×C×1×…).
    pub fn global_average_pool(&mut self, x: &str) -> String {
        self.emit("GlobalAveragePool", &[x], vec![])
    }

    /// `LpNormalization` along `axis` with `p` 1 or 2 (e.g. unit-length appearance embeddings).
    pub fn lp_normalization(&mut self, x: &str, axis: i64, p: i64) -> String {
        if p != 1 && p != 2 {
            self.invalid("LpNormalization", format!("p = {p}, must be 1 or 2"));
        }
        self.emit("LpNormalization", &[x], vec![Attr::int("axis", axis), Attr::int("p", p)])
    }

    /// Checks everything and returns the graph message.
    pub fn finish(self) -> Result<GraphProto, OnnxError> {
        if let Some(e) = self.errors.into_iter().next() {
            return Err(e);
        }
        validate::validate_graph(&self.graph)?;
        Ok(self.graph)
    }

    /// Checks everything and makes a model with `opset`, producer name `producer` and `metadata`;
    /// see [`ModelBuilder`] for more settings.
    pub fn build(self, opset: i64, producer: &str, metadata: &[(&str, &str)]) -> Result<Model, OnnxError> {
        let mut model = ModelBuilder::new(self).opset(opset);
        model.producer_name = producer.to_owned();
        metadata.iter().fold(model, |m, (k, v)| m.metadata(*k, *v)).build()
    }
}
