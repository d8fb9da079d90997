//! Tests of the ONNX writer: round trips, builder errors, and (when the setup venv exists) the
//! real ONNX checker, ONNX Runtime against numpy, and decoding a model written by `onnx.helper`.

use std::path::{Path, PathBuf};
use std::process::Command;

use proptest::prelude::*;

use super::proto::attribute_proto::AttributeType;
use super::proto::tensor_proto::DataType;
use super::proto::tensor_shape_proto::dimension;
use super::proto::type_proto;
use super::*;

/// Deterministic weights, computed the same way (in f64, then rounded) by the Python check.
fn det(n: usize, k: usize) -> Vec<f32> {
    (0..n).map(|i| ((((i * 37 + k * 11) % 17) as f64) * 0.02 - 0.15) as f32).collect()
}

/// The test graph: a 1×1 conv policy head plus two side branches using every helper.
fn example_graph() -> GraphBuilder {
    let batch = || Dim::param("batch");
    let mut g = GraphBuilder::new("example");
    let x = g.input("x", ElemType::F32, &[batch(), Dim::Fixed(4), Dim::Fixed(8), Dim::Fixed(1)]);
    let y = g.input("y", ElemType::F32, &[batch(), Dim::Fixed(3)]);
    let conv_w = g.initializer_f32("conv_w", &[3, 4, 1, 1], &det(12, 0));
    let conv_b = g.initializer_f32("conv_b", &[3], &det(3, 1));
    let fc_w = g.initializer_f32("fc_w", &[5, 24], &det(120, 2));
    let fc_b = g.initializer_f32("fc_b", &[5], &det(5, 3));
    let scale = g.initializer_f32("scale", &[4], &det(4, 4));
    let bias = g.initializer_f32("bias", &[4], &det(4, 5));
    let m = g.initializer_f32("m", &[3, 3], &det(9, 6));
    let four = g.initializer_f32("four", &[], &[4.0]);

    // policy: Conv 1×1 → Relu → Flatten → Gemm → Tanh, Concat with y, Reshape, Mul, Add
    let c = g.conv(&x, &conv_w, Some(&conv_b), &[1, 1], &[1, 1], &[0, 0, 0, 0]);
    let r = g.relu(&c);
    let f = g.flatten(&r, 1);
    let h = g.gemm(&f, &fc_w, Some(&fc_b), true);
    let t = g.tanh(&h);
    let cat = g.concat(&[&t, &y], 1);
    let rs = g.reshape(&cat, &[-1, 2, 4]);
    let mm = g.mul(&rs, &scale);
    let policy = g.add(&mm, &bias);
    g.rename(&policy, "policy");
    g.output("policy", ElemType::F32, &[batch(), Dim::Fixed(2), Dim::Fixed(4)]);

    // aux: Transpose(Softplus(Sigmoid(y·m) − Exp(y)/4)), through Identity
    let mat = g.matmul(&y, &m);
    let s = g.sigmoid(&mat);
    let e = g.exp(&y);
    let q = g.div(&e, &four);
    let d = g.sub(&s, &q);
    let sp = g.softplus(&d);
    let tr = g.transpose(&sp, &[1, 0]);
    let aux = g.identity(&tr);
    g.rename(&aux, "aux");
    g.output("aux", ElemType::F32, &[Dim::Fixed(3), batch()]);

    // embed: MaxPool → GlobalAveragePool → Flatten → LeakyRelu → Softmax → LpNormalization
    let mp = g.max_pool(&r, &[2, 1], &[2, 1], &[]);
    let gap = g.global_average_pool(&mp);
    let fl = g.flatten(&gap, 1);
    let lr = g.leaky_relu(&fl, 0.1);
    let sm = g.softmax(&lr, 1);
    let emb = g.lp_normalization(&sm, 1, 2);
    g.rename(&emb, "embed");
    g.output("embed", ElemType::F32, &[batch(), Dim::Fixed(3)]);
    g
}

fn example_model(opset: i64) -> Model {
    ModelBuilder::new(example_graph())
        .opset(opset)
        .producer("vibe-test", "0.0.1")
        .doc_string("writer test model")
        .metadata("obs_dim", "32")
        .metadata("kind", "policy")
        .build()
        .expect("example model builds")
}

#[test]
fn round_trip_preserves_the_model() {
    let model = example_model(DEFAULT_OPSET);
    let decoded = Model::from_bytes(&model.to_bytes()).unwrap();
    assert_eq!(decoded, model);
    decoded.validate().unwrap();
    let p = decoded.proto();
    assert_eq!(p.ir_version, 8);
    assert_eq!(decoded.opset(), Some(17));
    assert_eq!(p.producer_name, "vibe-test");
    assert_eq!(p.producer_version, "0.0.1");
    assert_eq!(decoded.metadata("obs_dim"), Some("32"));
    assert_eq!(decoded.metadata("missing"), None);
    let g = p.graph.as_ref().unwrap();
    assert_eq!(g.name, "example");
    let w = g.initializer.iter().find(|t| t.name == "fc_w").unwrap();
    assert_eq!(w.dims, vec![5, 24]);
    assert_eq!(w.data_type, DataType::Float as i32);
    assert_eq!(w.f32_values().unwrap(), det(120, 2));
    let shape = g.initializer.iter().find(|t| t.data_type == DataType::Int64 as i32).unwrap();
    assert_eq!(shape.i64_values().unwrap(), vec![-1, 2, 4]);
    let outputs: Vec<&str> = g.output.iter().map(|o| o.name.as_str()).collect();
    assert_eq!(outputs, ["policy", "aux", "embed"]);
    let Some(type_proto::Value::TensorType(tt)) = g.input[0].r#type.as_ref().unwrap().value.as_ref() else {
        panic!("input has no tensor type")
    };
    let dims = &tt.shape.as_ref().unwrap().dim;
    assert_eq!(dims[0].value, Some(dimension::Value::DimParam("batch".into())));
    assert_eq!(dims[1].value, Some(dimension::Value::DimValue(4)));
    let conv = g.node.iter().find(|n| n.op_type == "Conv").unwrap();
    let pads = conv.attribute.iter().find(|a| a.name == "pads").unwrap();
    assert_eq!(pads.r#type, AttributeType::Ints as i32);
    assert_eq!(pads.ints, vec![0, 0, 0, 0]);
}

#[test]
fn write_then_read_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.onnx");
    let model = example_model(13);
    model.write(&path).unwrap();
    let back = Model::from_bytes(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(back, model);
    assert_eq!(back.proto().ir_version, 7);
}

#[test]
fn graph_builder_build_shortcut() {
    let model = example_graph().build(21, "trainer", &[("a", "1"), ("b", "2")]).unwrap();
    assert_eq!(model.proto().ir_version, 10);
    assert_eq!(model.proto().producer_name, "trainer");
    assert_eq!(model.metadata("b"), Some("2"));
}

#[test]
fn ir_versions_follow_the_onnx_table() {
    let table = [(1, 3), (8, 3), (9, 4), (10, 5), (11, 6), (13, 7), (15, 8), (17, 8), (18, 8), (19, 9), (21, 10)];
    for (opset, ir) in table {
        assert_eq!(ir_version_for_opset(opset), Some(ir), "opset {opset}");
    }
    assert_eq!(ir_version_for_opset(28), Some(14));
    assert_eq!(ir_version_for_opset(0), None);
    assert_eq!(ir_version_for_opset(29), None);
    let err = ModelBuilder::new(example_graph()).opset(99).build().unwrap_err();
    assert_eq!(err, OnnxError::UnsupportedOpset(99));
}

/// A small valid graph to break in the error tests.
fn tiny() -> (GraphBuilder, String) {
    let mut g = GraphBuilder::new("tiny");
    let x = g.input("x", ElemType::F32, &[Dim::Fixed(1), Dim::Fixed(2)]);
    (g, x)
}

fn finish_err(g: GraphBuilder) -> OnnxError {
    g.finish().expect_err("the graph should be rejected")
}

#[test]
fn initializer_with_wrong_length_is_an_error() {
    let (mut g, x) = tiny();
    let w = g.initializer_f32("w", &[2, 3], &[1.0; 5]);
    let y = g.matmul(&x, &w);
    g.output(&y, ElemType::F32, &[]);
    assert_eq!(finish_err(g), OnnxError::TensorSize { name: "w".into(), dims: vec![2, 3], expected: 6, actual: 5 });
    let (mut g, _) = tiny();
    g.initializer_i64("s", &[3], &[1, 2]);
    assert!(matches!(finish_err(g), OnnxError::TensorSize { expected: 3, actual: 2, .. }));
    let (mut g, _) = tiny();
    g.initializer_f32("neg", &[-1], &[]);
    assert!(matches!(finish_err(g), OnnxError::InvalidDims { .. }));
    assert!(matches!(tensor_f32("t", &[2], &[1.0]), Err(OnnxError::TensorSize { .. })));
    assert!(tensor_i64("t", &[2, 2], &[1, 2, 3, 4]).is_ok());
}

#[test]
fn undefined_node_input_is_an_error() {
    let (mut g, x) = tiny();
    let y = g.add(&x, "nowhere");
    g.output(&y, ElemType::F32, &[]);
    let err = finish_err(g);
    assert!(matches!(&err, OnnxError::UnknownInput { input, .. } if input == "nowhere"), "{err}");
    assert!(err.to_string().contains("Add"), "{err}");
}

#[test]
fn input_from_a_later_node_is_an_error() {
    let (mut g, x) = tiny();
    g.node("Relu", &["later"], &["r"], []);
    g.node("Relu", &[&x], &["later"], []);
    g.output("r", ElemType::F32, &[]);
    assert!(matches!(finish_err(g), OnnxError::UnknownInput { input, .. } if input == "later"));
}

#[test]
fn duplicate_names_are_errors() {
    let (mut g, x) = tiny();
    g.node("Relu", &[&x], &["r"], []);
    g.node("Tanh", &[&x], &["r"], []);
    g.output("r", ElemType::F32, &[]);
    assert!(matches!(finish_err(g), OnnxError::DuplicateName { name, .. } if name == "r"));

    let (mut g, x) = tiny();
    g.node("Relu", &[&x], &["x"], []);
    assert!(matches!(finish_err(g), OnnxError::DuplicateName { name, .. } if name == "x"));

    let (mut g, _) = tiny();
    g.initializer_f32("x", &[1], &[1.0]);
    assert!(matches!(finish_err(g), OnnxError::DuplicateName { name, .. } if name == "x"));

    let (mut g, x) = tiny();
    let r = g.relu(&x);
    g.output(&r, ElemType::F32, &[]);
    g.output(&r, ElemType::F32, &[]);
    assert!(matches!(finish_err(g), OnnxError::DuplicateOutput(name) if name == r));

    let (mut g, x) = tiny();
    g.node("Concat", &[&x, &x], &["c"], [Attr::int("axis", 0), Attr::int("axis", 1)]);
    assert!(matches!(finish_err(g), OnnxError::DuplicateAttribute { attribute, .. } if attribute == "axis"));

    let err = ModelBuilder::new(tiny().0).metadata("k", "1").metadata("k", "2").build().unwrap_err();
    assert_eq!(err, OnnxError::DuplicateMetadataKey("k".into()));
}

#[test]
fn output_never_produced_is_an_error() {
    let (mut g, x) = tiny();
    g.relu(&x);
    g.output("y", ElemType::F32, &[]);
    assert_eq!(finish_err(g), OnnxError::OutputNotProduced("y".into()));
}

#[test]
fn bad_helper_arguments_are_errors() {
    let (mut g, x) = tiny();
    let w = g.initializer_f32("w", &[1, 1, 1, 1], &[1.0]);
    g.conv(&x, &w, None, &[1, 1], &[1], &[0, 0, 0, 0]);
    assert!(matches!(finish_err(g), OnnxError::InvalidArgument { op_type, .. } if op_type == "Conv"));

    let (mut g, x) = tiny();
    let w = g.initializer_f32("w", &[1, 1, 1, 1], &[1.0]);
    g.conv(&x, &w, None, &[1, 1], &[], &[0, 0]);
    assert!(matches!(finish_err(g), OnnxError::InvalidArgument { .. }));

    let (mut g, _) = tiny();
    g.concat(&[], 0);
    assert!(matches!(finish_err(g), OnnxError::InvalidArgument { op_type, .. } if op_type == "Concat"));

    let (mut g, x) = tiny();
    g.reshape(&x, &[-1, -1]);
    assert!(matches!(finish_err(g), OnnxError::InvalidArgument { op_type, .. } if op_type == "Reshape"));

    let (mut g, x) = tiny();
    g.lp_normalization(&x, 1, 3);
    assert!(matches!(finish_err(g), OnnxError::InvalidArgument { .. }));

    let (mut g, x) = tiny();
    g.max_pool(&x, &[], &[], &[]);
    assert!(matches!(finish_err(g), OnnxError::InvalidArgument { .. }));

    let mut g = GraphBuilder::new("");
    let x = g.input("x", ElemType::F32, &[Dim::Fixed(1)]);
    g.output(&x, ElemType::F32, &[Dim::Fixed(1)]);
    assert!(matches!(finish_err(g), OnnxError::EmptyName(_)));

    let mut g = GraphBuilder::new("g");
    g.input("x", ElemType::F32, &[Dim::Fixed(-2)]);
    assert!(matches!(finish_err(g), OnnxError::InvalidDims { .. }));
}

#[test]
fn rename_checks_its_arguments() {
    let (mut g, x) = tiny();
    let r = g.relu(&x);
    g.rename(&r, "x");
    assert!(matches!(finish_err(g), OnnxError::Rename { .. }));

    let (mut g, _) = tiny();
    g.rename("ghost", "y");
    assert!(matches!(finish_err(g), OnnxError::Rename { .. }));

    let (mut g, x) = tiny();
    let r = g.relu(&x);
    let t = g.tanh(&r);
    g.rename(&r, "hidden");
    g.rename(&t, "out");
    g.output("out", ElemType::F32, &[Dim::Fixed(1), Dim::Fixed(2)]);
    let graph = g.finish().unwrap();
    assert_eq!(graph.node[0].output, vec!["hidden".to_owned()]);
    assert_eq!(graph.node[1].input, vec!["hidden".to_owned()]);
    assert_eq!(graph.node[1].output, vec!["out".to_owned()]);
}

#[test]
fn fresh_names_avoid_user_names() {
    let mut g = GraphBuilder::new("g");
    let x = g.input("relu_0", ElemType::F32, &[Dim::Fixed(1)]);
    g.output("relu_1", ElemType::F32, &[Dim::Fixed(1)]);
    let r = g.relu(&x);
    assert_ne!(r, "relu_0");
    assert_ne!(r, "relu_1");
    let t = g.tanh(&r);
    assert_ne!(t, r);
    g.rename(&t, "relu_1");
    g.finish().unwrap();
}

#[test]
fn garbage_bytes_do_not_decode() {
    assert!(matches!(Model::from_bytes(&[0xff, 0xff, 0xff]), Err(OnnxError::Decode(_))));
    assert_eq!(Model::from_proto(Default::default()).validate(), Err(OnnxError::MissingGraph));
}

proptest! {
    #[test]
    fn tensors_round_trip_bit_exactly(data in proptest::collection::vec(any::<f32>(), 0..64), ints in proptest::collection::vec(any::<i64>(), 0..16)) {
        let mut g = GraphBuilder::new("t");
        let a = g.initializer_f32("a", &[data.len() as i64], &data);
        let b = g.initializer_i64("b", &[ints.len() as i64], &ints);
        g.output(&a, ElemType::F32, &[Dim::Fixed(data.len() as i64)]);
        g.output(&b, ElemType::I64, &[Dim::Fixed(ints.len() as i64)]);
        let model = g.build(DEFAULT_OPSET, "p", &[]).unwrap();
        let back = Model::from_bytes(&model.to_bytes()).unwrap();
        let graph = back.proto().graph.as_ref().unwrap();
        let got: Vec<u32> = graph.initializer[0].f32_values().unwrap().iter().map(|v| v.to_bits()).collect();
        let want: Vec<u32> = data.iter().map(|v| v.to_bits()).collect();
        prop_assert_eq!(got, want);
        prop_assert_eq!(graph.initializer[1].i64_values().unwrap(), ints);
    }
}

/// The setup venv's Python, or `None` (then the test skips, except under `CI=true`).
fn python() -> Option<PathBuf> {
    let from_env = std::env::var_os("VIBE_PYTHON").map(PathBuf::from).filter(|p| p.exists());
    let fallback = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.deps/venv/bin/python");
    let found = from_env.or_else(|| fallback.exists().then_some(fallback));
    if found.is_none() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "python venv not found (run scripts/setup); required when CI=true"
        );
        println!("skipped: python venv not found (run scripts/setup)");
    }
    found
}

fn run_python(python: &Path, script: &str, args: &[&str]) -> String {
    let out = Command::new(python).arg("-c").arg(script).args(args).output().expect("python starts");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "python failed ({}):\n{stdout}\n{stderr}", out.status);
    stdout
}

/// Loads each model, runs the full ONNX checker, checks the header fields, runs it in ONNX
/// Runtime and compares all three outputs with numpy.
const CHECK_SCRIPT: &str = r#"
import sys
import numpy as np
import onnx
import onnxruntime as ort

def det(n, k):
    return ((((np.arange(n) * 37 + k * 11) % 17) * 0.02) - 0.15).astype(np.float32)

args = sys.argv[1:]
for path, opset, ir in zip(args[0::3], args[1::3], args[2::3]):
    m = onnx.load(path)
    onnx.checker.check_model(m, full_check=True)
    assert m.ir_version == int(ir), (m.ir_version, ir)
    assert [(o.domain, o.version) for o in m.opset_import] == [("", int(opset))], m.opset_import
    assert m.producer_name == "vibe-test" and m.producer_version == "0.0.1"
    assert m.doc_string == "writer test model"
    assert {p.key: p.value for p in m.metadata_props} == {"obs_dim": "32", "kind": "policy"}
    assert m.graph.input[0].type.tensor_type.shape.dim[0].dim_param == "batch"
    assert [o.name for o in m.graph.output] == ["policy", "aux", "embed"]

    n = 2
    x = det(n * 4 * 8, 7).reshape(n, 4, 8, 1) * 3.0
    y = det(n * 3, 8).reshape(n, 3) * 4.0
    s = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    policy, aux, embed = s.run(None, {"x": x, "y": y})

    conv_w = det(12, 0).reshape(3, 4, 1, 1)
    conv_b = det(3, 1)
    fc_w = det(120, 2).reshape(5, 24)
    fc_b = det(5, 3)
    scale, bias = det(4, 4), det(4, 5)
    mm = det(9, 6).reshape(3, 3)

    c = np.einsum("mc,nchw->nmhw", conv_w[:, :, 0, 0], x) + conv_b[None, :, None, None]
    r = np.maximum(c, 0)
    h = r.reshape(n, -1) @ fc_w.T + fc_b
    cat = np.concatenate([np.tanh(h), y], axis=1)
    want_policy = cat.reshape(-1, 2, 4) * scale + bias

    sig = 1 / (1 + np.exp(-(y @ mm)))
    want_aux = np.log1p(np.exp(sig - np.exp(y) / 4)).T

    mp = r.reshape(n, 3, 4, 2, 1).max(axis=3)
    v = mp.mean(axis=(2, 3))
    v = np.where(v > 0, v, 0.1 * v)
    v = np.exp(v - v.max(axis=1, keepdims=True))
    v = v / v.sum(axis=1, keepdims=True)
    want_embed = v / np.linalg.norm(v, axis=1, keepdims=True)

    for name, got, want in [("policy", policy, want_policy), ("aux", aux, want_aux), ("embed", embed, want_embed)]:
        assert got.shape == want.shape, (name, got.shape, want.shape)
        err = float(np.max(np.abs(got - want)))
        assert err < 1e-5, (path, name, err)
        print(f"{path} opset {opset} {name}: max abs error {err:.2e}")
print("ok")
"#;

#[test]
fn onnx_checker_and_onnxruntime_accept_the_model() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let mut args = Vec::new();
    for opset in [13, DEFAULT_OPSET, 21] {
        let path = dir.path().join(format!("example_{opset}.onnx"));
        let model = example_model(opset);
        model.write(&path).unwrap();
        args.push(path.to_string_lossy().into_owned());
        args.push(opset.to_string());
        args.push(model.proto().ir_version.to_string());
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = run_python(&python, CHECK_SCRIPT, &args);
    println!("{out}");
    assert!(out.trim_end().ends_with("ok"));
}

/// Writes a model with `onnx.helper` (float_data, raw int64, every attribute kind) for decoding.
const MAKE_SCRIPT: &str = r#"
import sys
import numpy as np
import onnx
from onnx import helper, TensorProto

x = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["batch", 3])
out = helper.make_tensor_value_info("out", TensorProto.FLOAT, ["batch", 2])
w = helper.make_tensor("w", TensorProto.FLOAT, [2, 3], [0.5, -1.0, 2.0, 0.25, 3.0, -0.125])
shape = helper.make_tensor("shape", TensorProto.INT64, [2], np.array([-1, 2], dtype="<i8").tobytes(), raw=True)
t = helper.make_tensor("t", TensorProto.INT64, [3], [7, 8, 9])
gemm = helper.make_node("Gemm", ["x", "w"], ["g"], name="gemm", transB=1, alpha=0.5)
custom = helper.make_node("Custom", ["g"], ["c"], name="custom", domain="test.domain",
                          s="hello", fl=[1.5, -2.0], st=["a", "bc"], ii=[1, -2, 3], t=t, doc_string="custom op")
reshape = helper.make_node("Reshape", ["c", "shape"], ["out"], name="reshape")
graph = helper.make_graph([gemm, custom, reshape], "py_graph", [x], [out], [w, shape], doc_string="made by python")
model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17), helper.make_opsetid("test.domain", 1)],
                          producer_name="onnx-python", producer_version="1.2", ir_version=8, model_version=3)
helper.set_model_props(model, {"k": "v"})
onnx.save(model, sys.argv[1])
print("ok")
"#;

#[test]
fn decodes_a_model_written_by_onnx_helper() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("py.onnx");
    run_python(&python, MAKE_SCRIPT, &[&path.to_string_lossy()]);
    let model = Model::from_bytes(&std::fs::read(&path).unwrap()).unwrap();
    model.validate().unwrap();
    let p = model.proto();
    assert_eq!((p.ir_version, p.model_version), (8, 3));
    assert_eq!((p.producer_name.as_str(), p.producer_version.as_str()), ("onnx-python", "1.2"));
    assert_eq!(model.opset(), Some(17));
    assert_eq!(p.opset_import[1].domain, "test.domain");
    assert_eq!(model.metadata("k"), Some("v"));
    let g = p.graph.as_ref().unwrap();
    assert_eq!((g.name.as_str(), g.doc_string.as_str()), ("py_graph", "made by python"));

    let Some(type_proto::Value::TensorType(tt)) = g.input[0].r#type.as_ref().unwrap().value.as_ref() else {
        panic!("input has no tensor type")
    };
    assert_eq!(tt.elem_type, DataType::Float as i32);
    let dims: Vec<_> = tt.shape.as_ref().unwrap().dim.iter().map(|d| d.value.clone()).collect();
    assert_eq!(dims, vec![Some(dimension::Value::DimParam("batch".into())), Some(dimension::Value::DimValue(3))]);

    let w = &g.initializer[0];
    assert_eq!((w.name.as_str(), w.dims.as_slice()), ("w", &[2, 3][..]));
    assert!(w.raw_data.is_empty());
    assert_eq!(w.f32_values().unwrap(), vec![0.5, -1.0, 2.0, 0.25, 3.0, -0.125]);
    let shape = &g.initializer[1];
    assert!(!shape.raw_data.is_empty());
    assert_eq!(shape.i64_values().unwrap(), vec![-1, 2]);

    let gemm = &g.node[0];
    assert_eq!((gemm.op_type.as_str(), gemm.name.as_str()), ("Gemm", "gemm"));
    assert_eq!(
        (gemm.input.as_slice(), gemm.output.as_slice()),
        (&["x".to_owned(), "w".to_owned()][..], &["g".to_owned()][..])
    );
    let attr = |n: &proto::NodeProto, name: &str| n.attribute.iter().find(|a| a.name == name).unwrap().clone();
    let trans_b = attr(gemm, "transB");
    assert_eq!((trans_b.r#type, trans_b.i), (AttributeType::Int as i32, 1));
    let alpha = attr(gemm, "alpha");
    assert_eq!((alpha.r#type, alpha.f), (AttributeType::Float as i32, 0.5));

    let custom = &g.node[1];
    assert_eq!((custom.domain.as_str(), custom.doc_string.as_str()), ("test.domain", "custom op"));
    let s = attr(custom, "s");
    assert_eq!((s.r#type, s.s.as_slice()), (AttributeType::String as i32, &b"hello"[..]));
    let fl = attr(custom, "fl");
    assert_eq!((fl.r#type, fl.floats), (AttributeType::Floats as i32, vec![1.5, -2.0]));
    let st = attr(custom, "st");
    assert_eq!((st.r#type, st.strings), (AttributeType::Strings as i32, vec![b"a".to_vec(), b"bc".to_vec()]));
    let ii = attr(custom, "ii");
    assert_eq!((ii.r#type, ii.ints), (AttributeType::Ints as i32, vec![1, -2, 3]));
    let t = attr(custom, "t");
    assert_eq!(t.r#type, AttributeType::Tensor as i32);
    assert_eq!(t.t.unwrap().i64_values().unwrap(), vec![7, 8, 9]);
}
