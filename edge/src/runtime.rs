//! ONNX Runtime for the edge: the library loader and sessions are `vibe-ort`'s (re-exported
//! here); what is the edge's own is the int8 check of its quantised detectors on this CPU.

use std::path::Path;

pub use vibe_ort::{
    candidate_paths, environment, find_library, library_path, run_single_f32, session_builder, session_from_bytes,
    RuntimeError, ORT_VERSION,
};

/// A CPU session on a model file; a missing or unloadable file is one clear line. An int8 model
/// whose weights could saturate this CPU's int8 kernels is loaded with a warning
/// ([`int8_cpu_warning`]).
pub fn session_from_file(model: &Path, threads: usize) -> anyhow::Result<ort::session::Session> {
    let session = vibe_ort::session_from_file(model, threads)?;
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
