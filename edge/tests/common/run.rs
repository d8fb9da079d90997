//! What the `vibe-edge run` tests share: the binary, a camera for vtest.avi, the clip (or a
//! printed skip), a configuration writer and a runner.
//!
//! Include it with `#[path = "common/run.rs"] mod run_common;` (not through `mod common;`, which
//! also installs the counting allocator).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_vibe-edge");

/// A camera 20 m above the ground looking straight down, for vtest.avi's 768×576 frames.
pub const CAMERA: &str = "[image]\nwidth = 768\nheight = 576\n[intrinsics]\nfx = 800.0\nfy = 800.0\ncx = 384.0\ncy = 288.0\n[pose]\nrotation = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]\ntranslation = [0.0, 0.0, 20.0]\n";

/// vtest.avi, when it and the detector model are in ../shared (else a printed skip; under CI a
/// failure).
pub fn video() -> Option<PathBuf> {
    let p = vibe_shared::testdata::shared_dir().join("data/video/vtest.avi");
    let model = vibe_shared::testdata::shared_dir().join("models/yolox_nano.onnx");
    if p.is_file() && model.is_file() {
        Some(p)
    } else {
        assert!(!vibe_shared::testdata::in_ci(), "{} or the model is missing", p.display());
        eprintln!("skipped: {} or the model is missing", p.display());
        None
    }
}

/// Writes a camera and a configuration into `dir`; returns the configuration's path.
pub fn write_config(dir: &Path, tag: &str, video: &Path, max_frames: u64, extra: &str) -> PathBuf {
    std::fs::write(dir.join("cam.toml"), CAMERA).unwrap();
    let model = vibe_shared::testdata::shared_dir().join("models/yolox_nano.onnx");
    let text = format!(
        "[source]\nvideo = {:?}\nmax_frames = {max_frames}\n[detector]\nmodel = {:?}\n[tracker]\ncamera = \"cam.toml\"\n\
         [export]\ndir = \"out\"\nmot = true\nfsync_interval_ms = 100\n[metrics]\nport = 0\n\
         [pipeline]\nservice_prefix = \"vibe/test/{tag}-{}\"\nstall_timeout_ms = 1000\n{extra}",
        video.display().to_string(),
        model.display().to_string(),
        std::process::id()
    );
    let path = dir.join("edge.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// `vibe-edge run --config CONFIG ARGS…` with `env` set, to completion.
pub fn run_with(config: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    Command::new(BIN)
        .arg("run")
        .arg("--config")
        .arg(config)
        .args(args)
        .envs(env.iter().copied())
        .output()
        .expect("run vibe-edge")
}
