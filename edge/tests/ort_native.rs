//! ONNX Runtime through ort (load-dynamic, the 1.31.1 library from scripts/setup): models written
//! by vibe's own ONNX writer run and match hand-computed outputs; an int8 model made by
//! `onnxruntime.quantization` runs from Rust with the same output as ONNX Runtime in Python and
//! close to the fp32 model.

use std::path::PathBuf;
use std::process::Command;

use vibe_edge::runtime::{run_single_f32, session_from_bytes, session_from_file};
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

    // The int8 file really is quantised: it holds QuantizeLinear / DequantizeLinear nodes.
    let q = Model::from_bytes(&std::fs::read(&int8).unwrap()).unwrap();
    let quant_nodes = q.proto().graph.as_ref().unwrap().node.iter().filter(|n| n.op_type == "QuantizeLinear").count();
    assert!(quant_nodes >= 2, "expected QDQ nodes, found {quant_nodes}");

    let mut session = session_from_file(&int8, 1).expect("int8 session");
    let (_, rust_out) = run_single_f32(&mut session, &[1, 2, 8, 1], &x).expect("run int8");
    assert_eq!(rust_out.len(), 3);
    for (r, p) in rust_out.iter().zip(&python_out) {
        assert!((r - p).abs() < 1e-5, "Rust ort {rust_out:?} vs Python ort {python_out:?}");
    }
    let fp = conv_head_by_hand(&x, &wc, &bc, &wg, &bg);
    let scale = fp.iter().fold(0f32, |m, v| m.max(v.abs()));
    for (r, f) in rust_out.iter().zip(&fp) {
        assert!((r - f).abs() < 0.05 * scale, "int8 {rust_out:?} too far from fp32 {fp:?}");
    }
}

#[test]
fn missing_model_file_is_one_clear_line() {
    let err = session_from_file(std::path::Path::new("/nonexistent/model.onnx"), 1).unwrap_err().to_string();
    assert_eq!(err, "model file /nonexistent/model.onnx not found");
}
