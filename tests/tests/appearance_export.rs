//! Across the trainer and the edge: an appearance embedder trained by `vibe-train appearance`'s
//! library (tch) is exported as ONNX, accepted by the edge's loader (the contract's names, types,
//! sizes and metadata, checked by `vibe_edge::appearance::check_model` through ONNX Runtime), and
//! ONNX Runtime's embeddings of raw crop bytes equal tch's to 1e-4.
//!
//! The numeric comparison feeds the uint8 crops to ONNX Runtime 1.31 through the setup venv's
//! Python (this crate does not link ort itself); the test skips without the venv, except under
//! `CI=true`.

use std::path::{Path, PathBuf};
use std::process::Command;
use vibe_shared::formats::crops::CropFamily;
use vibe_trainer::appearance::export::{embedder_onnx, ExportInfo};
use vibe_trainer::appearance::synthetic::{generate, SyntheticSpec};
use vibe_trainer::appearance::train::{train, TrainConfig};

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

/// Checks the model with the full ONNX checker, runs it on the crops file in ONNX Runtime (one
/// thread) and writes the embeddings as raw little-endian float32.
const RUN_SCRIPT: &str = r#"
import sys
import numpy as np
import onnx
import onnxruntime as ort
model, crops, out, n, h, w = sys.argv[1:7]
onnx.checker.check_model(onnx.load(model), full_check=True)
x = np.fromfile(crops, dtype=np.uint8).reshape(int(n), int(h), int(w), 3)
so = ort.SessionOptions()
so.intra_op_num_threads = 1
s = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
assert [i.name for i in s.get_inputs()] == ["crops"] and s.get_inputs()[0].type == "tensor(uint8)"
(y,) = s.run(["embedding"], {"crops": x})
assert y.dtype == np.float32 and y.shape == (int(n), 128), (y.dtype, y.shape)
y.astype("<f4").tofile(out)
"#;

fn run_ort(python: &Path, model: &Path, crops: &[u8], n: usize, h: usize, w: usize, dir: &Path) -> Vec<f32> {
    let input = dir.join("crops.u8");
    let output = dir.join("embedding.f32");
    std::fs::write(&input, crops).unwrap();
    let args = [model.to_path_buf(), input, output.clone()];
    let out = Command::new(python)
        .arg("-c")
        .arg(RUN_SCRIPT)
        .args(&args)
        .args([n.to_string(), h.to_string(), w.to_string()])
        .output()
        .expect("python starts");
    assert!(
        out.status.success(),
        "python failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::read(&output).unwrap().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
}

#[test]
fn trained_embedder_loads_on_the_edge_and_ort_matches_tch() {
    // person crops at the family's real size, so that the edge's size check applies
    let (h, w) = (CropFamily::Person.height(), CropFamily::Person.width());
    let crops =
        generate(&SyntheticSpec { identities: 6, frames: 40, height: h, width: w, seed: 5, ..Default::default() });
    let cfg = TrainConfig { steps: 8, batch: 8, seed: 7, ..TrainConfig::default() };
    let trained = train(&[&crops], &cfg, |_, _| {}).expect("training");
    let dir = tempfile::tempdir().unwrap();
    let models = dir.path().join("models");
    std::fs::create_dir_all(&models).unwrap();
    let path = models.join("person.onnx");
    let info = ExportInfo {
        family: CropFamily::Person,
        height: h,
        width: w,
        trained_on: vec!["synthetic".into()],
        seed: cfg.seed,
        max_cosine: Some(0.25),
    };
    embedder_onnx(&trained.net, &info).expect("export").write(&path).unwrap();

    // the edge accepts the directory form of --appearance and reads the model's metadata
    let embedder = vibe_edge::appearance::Embedder::load(&models, 1, 8).expect("the edge loads the exported model");
    let loaded: Vec<_> = embedder.models().cloned().collect();
    assert_eq!(loaded.len(), 1);
    assert_eq!((loaded[0].family, loaded[0].dim), (CropFamily::Person, 128));
    assert_eq!(loaded[0].trained_on.as_deref(), Some("synthetic"));
    assert_eq!(embedder.dim(), 128);

    // ONNX Runtime on the raw bytes = tch on the same bytes
    let Some(python) = venv_python() else { return };
    let n = 9;
    let bytes = &crops.pixels[..n * crops.crop_bytes()];
    let want = trained.net.embed_bytes(bytes, h, w, n);
    let got = run_ort(&python, &path, bytes, n, h, w, dir.path());
    assert_eq!(got.len(), want.len());
    let max_diff = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    println!("largest |ort − tch| over {n} embeddings: {max_diff:e}");
    assert!(max_diff <= 1e-4, "ort and tch disagree by {max_diff}");
    // and the untrained network differs (the comparison is not between two constant outputs)
    let untrained = trained.untrained.embed_bytes(bytes, h, w, n);
    let moved = untrained.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(moved > 1e-3, "training moved the embeddings by only {moved}");
}
