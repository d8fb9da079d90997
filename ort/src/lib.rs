//! `vibe-ort`: ONNX Runtime loaded at run time from a shared library (ort's `load-dynamic`), so
//! no binary carries a copy of it and a missing library is one clear line, not a crash. The
//! edge's detector and embedder and the policy runtime open their sessions here.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::environment::Environment;

/// The ONNX Runtime version the workspace is built against (ort's `api-31`).
pub const ORT_VERSION: &str = "1.31.1";

/// Why ONNX Runtime could not be made ready.
#[derive(Debug, Clone, thiserror::Error)]
pub enum RuntimeError {
    #[error("ONNX Runtime library not found (looked in: {looked}); run scripts/setup, or set ORT_DYLIB_PATH to libonnxruntime.so.{ORT_VERSION}")]
    NotFound { looked: String },
    #[error("ONNX Runtime library {path} could not be loaded: {reason}; run scripts/setup to install libonnxruntime.so.{ORT_VERSION}")]
    LoadFailed { path: PathBuf, reason: String },
}

/// Where to look for `libonnxruntime.so`: `$ORT_DYLIB_PATH` alone when it is set (a path the
/// user chose is never silently replaced); otherwise the installed layout of the Debian package
/// (`../lib/vibe/` from the binary: `/usr/bin/vibe-edge` loads `/usr/lib/vibe/`), the path cargo
/// was pointed at when this binary was built (`.deps/` of the checkout), then `lib/` beside the
/// binary.
pub fn candidate_paths() -> Vec<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        return vec![PathBuf::from(p)];
    }
    let file = format!("libonnxruntime.so.{ORT_VERSION}");
    let exe_dir = std::env::current_exe().ok().as_deref().and_then(Path::parent).map(Path::to_path_buf);
    let mut paths = Vec::new();
    if let Some(dir) = exe_dir.as_deref().filter(|d| d.ends_with("bin")).and_then(Path::parent) {
        paths.push(dir.join("lib").join("vibe").join(&file));
    }
    if let Some(p) = option_env!("ORT_DYLIB_PATH") {
        paths.push(PathBuf::from(p));
    }
    if let Some(dir) = exe_dir {
        paths.push(dir.join("lib").join(&file));
    }
    paths
}

/// The first candidate library that exists.
pub fn find_library() -> Result<PathBuf, RuntimeError> {
    let candidates = candidate_paths();
    candidates.iter().find(|p| p.is_file()).cloned().ok_or_else(|| RuntimeError::NotFound {
        looked: candidates.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "),
    })
}

static ENVIRONMENT: OnceLock<Result<(PathBuf, Environment), RuntimeError>> = OnceLock::new();

/// The process-wide ONNX Runtime environment, loaded on first use.
pub fn environment() -> Result<&'static Environment, RuntimeError> {
    match ENVIRONMENT.get_or_init(load) {
        Ok((_, env)) => Ok(env),
        Err(e) => Err(e.clone()),
    }
}

/// The library file the environment was loaded from (loads it if needed).
pub fn library_path() -> Result<&'static Path, RuntimeError> {
    match ENVIRONMENT.get_or_init(load) {
        Ok((path, _)) => Ok(path),
        Err(e) => Err(e.clone()),
    }
}

fn load() -> Result<(PathBuf, Environment), RuntimeError> {
    let path = find_library()?;
    let failed = |reason: String| RuntimeError::LoadFailed { path: path.clone(), reason };
    let builder = ort::init_from(&path).map_err(|e| failed(e.to_string()))?;
    let env = builder.with_name("vibe").build().map_err(|e| failed(e.to_string()))?;
    Ok((path, env))
}

/// A CPU session builder with `threads` intra-op threads and full graph optimisation.
pub fn session_builder(threads: usize) -> anyhow::Result<ort::session::builder::SessionBuilder> {
    use ort::session::{builder::GraphOptimizationLevel, Session};
    let env = environment()?;
    let builder = Session::builder(env).map_err(|e| anyhow::anyhow!("ONNX Runtime: {e}"))?;
    let builder = builder
        .with_optimization_level(GraphOptimizationLevel::All)
        .map_err(|e| anyhow::anyhow!("ONNX Runtime: {e}"))?;
    builder.with_intra_threads(threads).map_err(|e| anyhow::anyhow!("ONNX Runtime: {e}"))
}

/// A CPU session on a model file; a missing or unloadable file is one clear line.
pub fn session_from_file(model: &Path, threads: usize) -> anyhow::Result<ort::session::Session> {
    if !model.is_file() {
        anyhow::bail!("model file {} not found", model.display());
    }
    session_builder(threads)?
        .commit_from_file(model)
        .map_err(|e| anyhow::anyhow!("ONNX Runtime could not load model {}: {e}", model.display()))
}

/// A CPU session on a model held in memory (models written by the ONNX writer in tests).
pub fn session_from_bytes(model: &[u8], threads: usize) -> anyhow::Result<ort::session::Session> {
    session_builder(threads)?
        .commit_from_memory(model)
        .map_err(|e| anyhow::anyhow!("ONNX Runtime could not load the model: {e}"))
}

/// Runs a session with one f32 input and returns its first output's shape and values (copied).
/// For checks and tests; the detector's hot path binds its own reused buffers instead.
pub fn run_single_f32(
    session: &mut ort::session::Session,
    shape: &[usize],
    data: &[f32],
) -> anyhow::Result<(Vec<i64>, Vec<f32>)> {
    let input = ort::value::TensorRef::from_array_view((shape.to_vec(), data))
        .map_err(|e| anyhow::anyhow!("input tensor: {e}"))?;
    let outputs = session.run(ort::inputs![input]).map_err(|e| anyhow::anyhow!("ONNX Runtime run: {e}"))?;
    let (out_shape, values) =
        outputs[0].try_extract_tensor::<f32>().map_err(|e| anyhow::anyhow!("output tensor: {e}"))?;
    Ok((out_shape.to_vec(), values.to_vec()))
}
