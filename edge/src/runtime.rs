//! ONNX Runtime, loaded at run time from a shared library (ort's `load-dynamic`), so the edge
//! binary carries no copy of it and a missing library is one clear line, not a crash.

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
    let env = builder.with_name("vibe-edge").build().map_err(|e| failed(e.to_string()))?;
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

/// A CPU session on a model file; a missing or unloadable file is one clear line. An int8 model
/// whose weights could saturate this CPU's int8 kernels is loaded with a warning
/// ([`int8_cpu_warning`]).
pub fn session_from_file(model: &Path, threads: usize) -> anyhow::Result<ort::session::Session> {
    if !model.is_file() {
        anyhow::bail!("model file {} not found", model.display());
    }
    let session = session_builder(threads)?
        .commit_from_file(model)
        .map_err(|e| anyhow::anyhow!("ONNX Runtime could not load model {}: {e}", model.display()))?;
    warn_if_int8_saturates(&session, model);
    Ok(session)
}

/// The x86 extensions that choose ONNX Runtime's int8 (u8 × s8) kernels on this CPU.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CpuInt8 {
    /// AVX2: `vpmaddubsw` kernels, whose int16 pair sums saturate for 8-bit weights.
    pub avx2: bool,
    /// AVX-512 (F and BW): wider kernels, same int16 saturation.
    pub avx512: bool,
    /// AVX512-VNNI, AVX-VNNI or AMX-INT8: int32 accumulation, no saturation.
    pub vnni: bool,
}

impl CpuInt8 {
    /// This machine's extensions (all false off x86-64).
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            CpuInt8 {
                avx2: std::arch::is_x86_feature_detected!("avx2"),
                avx512: std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw"),
                // (every CPU with AMX-INT8 also has AVX512-VNNI)
                vnni: std::arch::is_x86_feature_detected!("avx512vnni")
                    || std::arch::is_x86_feature_detected!("avxvnni"),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            CpuInt8 { avx2: false, avx512: false, vnni: false }
        }
    }

    /// The weights' type `scripts/python/quantize.py --weights auto` chooses here: s8 with VNNI,
    /// u8 (U8U8 kernels, which cannot saturate) without.
    pub fn int8_weights(&self) -> &'static str {
        if self.vnni {
            "s8"
        } else {
            "u8"
        }
    }

    /// One word per extension, e.g. `avx2+avx512+vnni`, for logs and BENCHMARKS.md.
    pub fn describe(&self) -> String {
        let names: Vec<&str> = [(self.avx2, "avx2"), (self.avx512, "avx512"), (self.vnni, "vnni")]
            .iter()
            .filter_map(|&(has, name)| has.then_some(name))
            .collect();
        if names.is_empty() {
            "no avx2".to_string()
        } else {
            names.join("+")
        }
    }
}

/// Why an int8 model may compute wrong results on `cpu`, from its `vibe.quant.*` metadata (as
/// `quantize.py` writes it): full 8-bit s8 weights with u8 activations need VNNI, else ONNX
/// Runtime's kernels can saturate. `None` for fp32 models, models without the metadata and safe
/// models (u8 or 7-bit weights, or a VNNI CPU).
pub fn int8_cpu_warning(metadata: &dyn Fn(&str) -> Option<String>, cpu: CpuInt8) -> Option<String> {
    let weights = metadata("vibe.quant.weights")?;
    let activations = metadata("vibe.quant.activations").unwrap_or_default();
    if weights != "s8" || cpu.vnni || !matches!(activations.as_str(), "u8" | "dynamic") {
        return None;
    }
    let made_on = metadata("vibe.quant.cpu_flags").unwrap_or_else(|| "unknown".into());
    Some(format!(
        "this int8 model has 8-bit s8 weights (quantised on a CPU with {made_on}); this CPU ({}) has no \
         VNNI, so ONNX Runtime's u8 x s8 kernels can saturate and the detections may differ from the fp32 \
         model: quantise it again on this machine (vibe-edge quantize chooses u8 weights here)",
        cpu.describe()
    ))
}

pub(crate) fn warn_if_int8_saturates(session: &ort::session::Session, model: &Path) {
    let Ok(meta) = session.metadata() else { return };
    if let Some(why) = int8_cpu_warning(&|key| meta.custom(key), CpuInt8::detect()) {
        tracing::warn!(model = %model.display(), "{why}");
    }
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
