//! ONNX Runtime through ort (load-dynamic, the 1.31.1 library from scripts/setup): models written
//! by vibe's own ONNX writer run and match hand-computed outputs; an int8 model made by
//! `onnxruntime.quantization` runs from Rust with the same output as ONNX Runtime in Python, its
//! int8 kernels compute the quantised model on this CPU, and it stays within two output
//! quantisation steps of the fp32 model (bounds that hold on AVX2, AVX-512 and VNNI alike).

use std::path::PathBuf;
use std::process::Command;

use vibe_edge::detect::{session_with, OptLevel, SessionOptions};
use vibe_edge::runtime::{int8_cpu_warning, run_single_f32, session_from_bytes, session_from_file, CpuInt8};
use vibe_shared::onnx::{Dim, ElemType, GraphBuilder, Model};

#[test]
fn writer_model_matches_hand_computation() {
    let model = vibe_edge::doctor::reference_model().expect("valid model");
    let mut session = session_from_bytes(&model.to_bytes(), 1).expect("session");
    let (shape, y) = run_single_f32(&mut session, &[1, 4], &[1.0, 2.0, 3.0, 4.0]).expect("run");
    // W = [[1, 0, −1, 2], [.5, .5, .5, .5], [−1, −1, 0, 0]], b = (.1, −.2, .3):
    // W x = (1 − 3 + 8, 0.5·10, −3) = (6, 5, −3); + b = (6.1, 4.8, −2.7); relu → (6.1, 4.8, 0).
    assert_eq!(shape, vec![1, 3]);
    let want = [6.1f32, 4.8, 0.0];
    for (g, w) in y.iter().zip(want) {
        assert!((g - w).abs() < 1e-6, "{y:?}");
    }
}

/// x [1, 2, 8, 1] → 1×1 Conv (2 → 4 channels) → Relu → Flatten → Gemm (32 → 3): the shape of
/// the policy's LiDAR head, small.
fn conv_head_model() -> (Model, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let wc: Vec<f32> = (0..8).map(|i| 0.3 * ((i as f32) * 0.7).sin()).collect();
    let bc: Vec<f32> = vec![0.05, -0.02, 0.1, 0.0];
    let wg: Vec<f32> = (0..96).map(|i| 0.2 * ((i as f32) * 1.3).cos()).collect();
    let bg: Vec<f32> = vec![0.01, 0.02, -0.03];
    let mut g = GraphBuilder::new("conv_head");
    let x = g.input("x", ElemType::F32, &[Dim::Fixed(1), Dim::Fixed(2), Dim::Fixed(8), Dim::Fixed(1)]);
    let w = g.initializer_f32("Wc", &[4, 2, 1, 1], &wc);
    let b = g.initializer_f32("bc", &[4], &bc);
    let c = g.conv(&x, &w, Some(&b), &[1, 1], &[1, 1], &[0, 0, 0, 0]);
    let r = g.relu(&c);
    let f = g.flatten(&r, 1);
    let w2 = g.initializer_f32("Wg", &[3, 32], &wg);
    let b2 = g.initializer_f32("bg", &[3], &bg);
    let y = g.gemm(&f, &w2, Some(&b2), true);
    g.rename(&y, "y");
    g.output("y", ElemType::F32, &[Dim::Fixed(1), Dim::Fixed(3)]);
    (g.build(17, "vibe-test", &[]).expect("valid model"), wc, bc, wg, bg)
}

/// The same network computed by hand: channel mixing per beam, relu, then a dense layer over the
/// (channel, beam) flattening.
fn conv_head_by_hand(x: &[f32], wc: &[f32], bc: &[f32], wg: &[f32], bg: &[f32]) -> Vec<f32> {
    let mut hidden = [0f32; 32];
    for o in 0..4 {
        for beam in 0..8 {
            let v = bc[o] + wc[o * 2] * x[beam] + wc[o * 2 + 1] * x[8 + beam];
            hidden[o * 8 + beam] = v.max(0.0);
        }
    }
    (0..3).map(|k| bg[k] + (0..32).map(|j| wg[k * 32 + j] * hidden[j]).sum::<f32>()).collect()
}

fn test_input() -> Vec<f32> {
    (0..16).map(|i| ((i as f32) * 0.37).sin()).collect()
}

#[test]
fn conv_model_matches_hand_computation() {
    let (model, wc, bc, wg, bg) = conv_head_model();
    let mut session = session_from_bytes(&model.to_bytes(), 1).expect("session");
    let x = test_input();
    let (shape, y) = run_single_f32(&mut session, &[1, 2, 8, 1], &x).expect("run");
    assert_eq!(shape, vec![1, 3]);
    let want = conv_head_by_hand(&x, &wc, &bc, &wg, &bg);
    for (g, w) in y.iter().zip(&want) {
        assert!((g - w).abs() < 1e-5, "ort {y:?} vs hand {want:?}");
    }
}

fn venv_python() -> Option<PathBuf> {
    let p = std::env::var_os("VIBE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.deps/venv/bin/python"));
    if p.is_file() {
        return Some(p);
    }
    assert!(
        !vibe_shared::testdata::in_ci(),
        "the venv python {} is missing under CI; scripts/setup installs it",
        p.display()
    );
    eprintln!("skipped: python venv not found at {} (run scripts/setup)", p.display());
    None
}

/// The quantisation step of the int8 model's output `y`: the scale of the DequantizeLinear that
/// produces it (QDQ format), read from the model file.
fn output_step(model: &Model, output: &str) -> f32 {
    let graph = model.proto().graph.as_ref().expect("a graph");
    let dq = graph
        .node
        .iter()
        .find(|n| n.op_type == "DequantizeLinear" && n.output.first().map(String::as_str) == Some(output))
        .expect("a DequantizeLinear producing the output");
    let scale = graph.initializer.iter().find(|t| t.name == dq.input[1]).expect("the output scale initializer");
    match scale.float_data.first() {
        Some(v) => *v,
        None => f32::from_le_bytes(scale.raw_data[..4].try_into().expect("4 raw bytes")),
    }
}

fn metadata<'a>(model: &'a Model, key: &str) -> Option<&'a str> {
    model.proto().metadata_props.iter().find(|p| p.key == key).map(|p| p.value.as_str())
}

/// The int8 kernels must compute the quantised model, on every x86-64 CPU: ONNX Runtime's fused
/// int8 kernels (full optimisation) agree with the same QDQ model evaluated operator by operator
/// in fp32 (optimisation disabled: dequantise, float op, quantise) to within one step of the
/// output's quantisation, and both with the fp32 network to within two steps. On a CPU without
/// VNNI, s8 weights make the u8 × s8 kernels saturate (measured on AMD EPYC, AVX2: 2.0 steps
/// from the QDQ reference, 2.2 from fp32, 13 % of the output); `quantize.py --weights auto`
/// makes u8 weights there (U8U8 kernels) and says so in the model's metadata.
#[test]
fn int8_model_from_onnxruntime_quantization_runs_like_python() {
    let Some(python) = venv_python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let fp32 = dir.path().join("head_fp32.onnx");
    let int8 = dir.path().join("head_int8.onnx");
    let input_json = dir.path().join("input.json");
    let (model, wc, bc, wg, bg) = conv_head_model();
    model.write(&fp32).unwrap();
    let x = test_input();
    std::fs::write(&input_json, format!("{{\"shape\": [1, 2, 8, 1], \"values\": {x:?}}}")).unwrap();

    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scripts/python/quantize.py");
    let out = Command::new(&python)
        .arg(&script)
        .args([fp32.as_os_str(), int8.as_os_str()])
        .args(["--mode", "static-qdq", "--calib-random", "64", "--seed", "3", "--run-input"])
        .arg(&input_json)
        .output()
        .expect("run quantize.py");
    assert!(out.status.success(), "quantize.py failed: {}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().expect("quantize.py printed the int8 output");
    let python_out: Vec<f32> = line
        .split_once("\"values\": [")
        .and_then(|(_, rest)| rest.split_once(']'))
        .map(|(vals, _)| vals.split(',').map(|v| v.trim().parse::<f32>().expect("a number")).collect())
        .expect("JSON output");

    // The int8 file really is quantised: it holds QuantizeLinear / DequantizeLinear nodes, and its
    // metadata says whether the weights were cut to 7 bits, as this CPU needs.
    let q = Model::from_bytes(&std::fs::read(&int8).unwrap()).unwrap();
    let quant_nodes = q.proto().graph.as_ref().unwrap().node.iter().filter(|n| n.op_type == "QuantizeLinear").count();
    assert!(quant_nodes >= 2, "expected QDQ nodes, found {quant_nodes}");
    let cpu = CpuInt8::detect();
    let want_weights = cpu.int8_weights();
    assert_eq!(metadata(&q, "vibe.quant.weights"), Some(want_weights), "CPU {}", cpu.describe());
    assert_eq!(metadata(&q, "vibe.quant.activations"), Some("u8"));

    // Rust and Python run the same library on the same machine: the same numbers.
    let mut session = session_from_file(&int8, 1).expect("int8 session");
    let (_, rust_out) = run_single_f32(&mut session, &[1, 2, 8, 1], &x).expect("run int8");
    assert_eq!(rust_out.len(), 3);
    for (r, p) in rust_out.iter().zip(&python_out) {
        assert!((r - p).abs() < 1e-5, "Rust ort {rust_out:?} vs Python ort {python_out:?}");
    }

    let step = output_step(&q, "y");
    assert!(step > 0.0 && step.is_finite(), "output step {step}");
    let plain = SessionOptions { opt_level: OptLevel::Disable, config: vec![] };
    let mut reference = session_with(&int8, 1, &plain).expect("unoptimised int8 session");
    let (_, qdq_out) = run_single_f32(&mut reference, &[1, 2, 8, 1], &x).expect("run unoptimised int8");
    let fp = conv_head_by_hand(&x, &wc, &bc, &wg, &bg);
    let steps = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(p, q)| (p - q).abs()).fold(0f32, f32::max) / step;
    eprintln!(
        "CPU {}: weights {want_weights}; int8 kernels vs QDQ reference {:.2} output steps, vs fp32 {:.2} (step {step})",
        cpu.describe(),
        steps(&rust_out, &qdq_out),
        steps(&rust_out, &fp)
    );
    for (r, q) in rust_out.iter().zip(&qdq_out) {
        assert!(
            (r - q).abs() <= 1.01 * step,
            "int8 kernels {rust_out:?} vs the QDQ model computed in fp32 {qdq_out:?}: more than one output step \
             ({step}) apart on CPU {}",
            cpu.describe()
        );
    }
    for (r, f) in rust_out.iter().zip(&fp) {
        assert!((r - f).abs() <= 2.0 * step, "int8 {rust_out:?} more than two output steps ({step}) from fp32 {fp:?}");
    }
}

/// An int8 model made for a VNNI CPU (full 8-bit weights) is flagged on a CPU without VNNI, and
/// only there; fp32 models and 7-bit models never are.
#[test]
fn int8_model_for_vnni_is_flagged_on_cpus_without_it() {
    let meta = |weights: &'static str| {
        move |key: &str| match key {
            "vibe.quant.weights" => Some(weights.to_string()),
            "vibe.quant.activations" => Some("u8".to_string()),
            "vibe.quant.cpu_flags" => Some("avx2,avx512f,avx512_vnni".to_string()),
            _ => None,
        }
    };
    let avx2 = CpuInt8 { avx2: true, avx512: false, vnni: false };
    let vnni = CpuInt8 { avx2: true, avx512: true, vnni: true };
    let s8 = meta("s8");
    let warning = int8_cpu_warning(&s8, avx2).expect("flagged on AVX2");
    assert!(warning.contains("avx512_vnni") && warning.contains("quantise it again"), "{warning}");
    assert_eq!(int8_cpu_warning(&s8, vnni), None);
    assert_eq!(int8_cpu_warning(&meta("u8"), avx2), None);
    assert_eq!(int8_cpu_warning(&meta("s8-7bit"), avx2), None);
    assert_eq!(int8_cpu_warning(&|_: &str| None, avx2), None, "fp32 model");
}

#[test]
fn missing_model_file_is_one_clear_line() {
    let err = session_from_file(std::path::Path::new("/nonexistent/model.onnx"), 1).unwrap_err().to_string();
    assert_eq!(err, "model file /nonexistent/model.onnx not found");
}
