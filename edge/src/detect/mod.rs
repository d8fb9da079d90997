//! The detector: a COCO detector run through ONNX Runtime, its preprocessing, its output
//! decoder, class-aware NMS, and the mapping of COCO classes to road-user classes.
//!
//! Two model families, chosen by [`ModelKind`]: YOLOX (the default, `yolox_nano.onnx`) and
//! FastestDet (`fastestdet.onnx`); their exact layouts are in ../shared/models/README.md.
//! Buffers (resized frame, input tensor, box list) are made once in [`Detector::new`].

pub mod agree;
pub mod decode;
pub mod eval;
pub mod overlay;
pub mod preprocess;
pub mod quantize;
pub mod run;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use opencv::core::Mat;

pub use decode::{Candidate, ScoreThresholds};
pub use preprocess::Resample;
use preprocess::{Fit, InputSpec, Preprocessor};

/// IoU above which NMS drops the weaker of two boxes of one class (the reference setting of
/// both models' own demos).
pub const DEFAULT_NMS_IOU: f64 = 0.45;
/// Intra-op threads of the ONNX Runtime session by default (the edge box has 2 cores).
pub const DEFAULT_THREADS: usize = 2;
/// Environment variable naming an extra folder searched for model files.
pub const MODELS_ENV: &str = "VIBE_MODELS";

/// Which detector family a model file belongs to (its input and output layout).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelKind {
    /// YOLOX (Megvii): 416×416 letterbox, BGR 0–255, output `[1, 3549, 85]`.
    Yolox,
    /// FastestDet: 352×352 stretch, BGR / 255, output `[1, 85, 22, 22]`.
    FastestDet,
}

impl ModelKind {
    /// The file name looked for when no model path is given.
    pub fn default_file(self) -> &'static str {
        match self {
            Self::Yolox => "yolox_nano.onnx",
            Self::FastestDet => "fastestdet.onnx",
        }
    }

    /// The model's input layout.
    pub fn input_spec(self) -> InputSpec {
        match self {
            Self::Yolox => InputSpec {
                side: 416,
                fit: Fit::Letterbox { pad: 114.0 },
                resample: Resample::Linear,
                value_scale: 1.0,
            },
            // Bilinear, although FastestDet's own ONNX Runtime demo uses INTER_AREA: area
            // resampling gives precision 0.479 instead of 0.456 on PETS09-S2L1 at score 0.5 (same
            // recall) but costs 3–7 ms more per frame here, as much as the model's inference
            // (BENCHMARKS.md); `DetectorConfig::resample` chooses it.
            Self::FastestDet => {
                InputSpec { side: 352, fit: Fit::Stretch, resample: Resample::Linear, value_scale: 1.0 / 255.0 }
            }
        }
    }

    /// Short name as used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Yolox => "yolox",
            Self::FastestDet => "fastestdet",
        }
    }
}

/// How non-maximum suppression groups boxes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NmsMode {
    /// Within each road-user class only (the YOLOX reference setting; the default).
    #[default]
    ClassAware,
    /// Across all classes: a box is dropped when any higher-scoring box overlaps it (the setting
    /// of FastestDet's own demo).
    Agnostic,
}

/// ONNX Runtime graph optimisation level (`GraphOptimizationLevel`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OptLevel {
    /// No graph rewrites.
    Disable,
    /// Basic: constant folding, redundant-node removal.
    Basic,
    /// Extended: also the fusions of complex nodes (QDQ → QLinear* among them).
    Extended,
    /// All: also the layout rewrites (NCHWc); the default.
    #[default]
    All,
}

/// ONNX Runtime session settings beyond the thread count.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SessionOptions {
    /// Graph optimisation level (default [`OptLevel::All`]).
    pub opt_level: OptLevel,
    /// Extra session configuration entries (`key`, `value`), e.g.
    /// `("session.qdqisint8allowed", "1")`; passed to ONNX Runtime unchecked.
    pub config: Vec<(String, String)>,
}

/// A CPU session on `model` with `threads` intra-op threads and `options`; a missing or
/// unloadable file is one clear line.
pub fn session_with(model: &Path, threads: usize, options: &SessionOptions) -> anyhow::Result<ort::session::Session> {
    use ort::session::builder::GraphOptimizationLevel as G;
    if options == &SessionOptions::default() {
        return crate::runtime::session_from_file(model, threads);
    }
    if !model.is_file() {
        anyhow::bail!("model file {} not found", model.display());
    }
    let mut builder = crate::runtime::session_builder(threads)?;
    let level = match options.opt_level {
        OptLevel::Disable => G::Disable,
        OptLevel::Basic => G::Level1,
        OptLevel::Extended => G::Level2,
        OptLevel::All => G::All,
    };
    builder = builder.with_optimization_level(level).map_err(|err| anyhow::anyhow!("ONNX Runtime: {err}"))?;
    for (k, v) in &options.config {
        builder =
            builder.with_config_entry(k, v).map_err(|err| anyhow::anyhow!("ONNX Runtime option {k}={v}: {err}"))?;
    }
    let session = builder
        .commit_from_file(model)
        .map_err(|err| anyhow::anyhow!("ONNX Runtime could not load model {}: {err}", model.display()))?;
    crate::runtime::warn_if_int8_saturates(&session, model);
    Ok(session)
}

/// Everything that configures a detector.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorConfig {
    /// Model family.
    pub kind: ModelKind,
    /// Model file; `None` searches [`model_search_dirs`] for [`ModelKind::default_file`].
    pub model: Option<PathBuf>,
    /// Minimum score per road-user class (default 0.3 each).
    pub thresholds: ScoreThresholds,
    /// NMS IoU threshold (default [`DEFAULT_NMS_IOU`]).
    pub nms_iou: f64,
    /// Class-aware (default) or class-agnostic NMS.
    pub nms_mode: NmsMode,
    /// When set, also merge boxes of different vehicle classes (car/bus/truck) overlapping by
    /// more than this IoU, keeping the higher score ([`decode::merge_vehicle_classes`]);
    /// default `None`: plain class-aware NMS, the reference setting.
    pub merge_vehicles_iou: Option<f64>,
    /// ONNX Runtime intra-op threads (default [`DEFAULT_THREADS`]).
    pub threads: usize,
    /// Further ONNX Runtime session settings (default: full graph optimisation, no entries).
    pub session: SessionOptions,
    /// Resampling of the frame to the model input; `None` (the default): the kind's own
    /// ([`ModelKind::input_spec`], bilinear for both).
    pub resample: Option<Resample>,
}

impl Default for DetectorConfig {
    /// YOLOX-nano from the default folders, thresholds 0.3, NMS IoU 0.45, 2 threads.
    fn default() -> Self {
        Self {
            kind: ModelKind::Yolox,
            model: None,
            thresholds: ScoreThresholds::default(),
            nms_iou: DEFAULT_NMS_IOU,
            nms_mode: NmsMode::ClassAware,
            merge_vehicles_iou: None,
            threads: DEFAULT_THREADS,
            session: SessionOptions::default(),
            resample: None,
        }
    }
}

/// Folders searched for a model file, in order: `../shared/models` (from the working
/// directory), the shared folder of this checkout (`$VIBE_SHARED_DIR/models`), `$VIBE_MODELS`.
pub fn model_search_dirs() -> Vec<PathBuf> {
    let mut dirs = vec![PathBuf::from("../shared/models"), vibe_shared::reference::shared_dir().join("models")];
    if let Some(d) = std::env::var_os(MODELS_ENV) {
        dirs.push(PathBuf::from(d));
    }
    dirs
}

/// The model file to load: `explicit` if given (it must exist), else the first default file
/// found in [`model_search_dirs`]; the error is one line naming where it looked.
pub fn resolve_model(kind: ModelKind, explicit: Option<&Path>) -> anyhow::Result<PathBuf> {
    if let Some(p) = explicit {
        if !p.is_file() {
            anyhow::bail!("model file {} not found", p.display());
        }
        return Ok(p.to_path_buf());
    }
    let dirs = model_search_dirs();
    dirs.iter().map(|d| d.join(kind.default_file())).find(|p| p.is_file()).ok_or_else(|| {
        let looked: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
        anyhow::anyhow!(
            "no {} model given and {} not found in {} (pass --model, or set {MODELS_ENV} to a folder holding it)",
            kind.name(),
            kind.default_file(),
            looked.join(", ")
        )
    })
}

/// Time spent per stage, summed over the frames it was measured on.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Resize and tensor fill.
    pub preprocess: Duration,
    /// ONNX Runtime `run`.
    pub inference: Duration,
    /// Output decoding and NMS.
    pub postprocess: Duration,
}

/// A loaded detector with its reusable buffers.
pub struct Detector {
    kind: ModelKind,
    model: PathBuf,
    config: DetectorConfig,
    session: ort::session::Session,
    pre: Preprocessor,
    boxes: Vec<Candidate>,
}

impl Detector {
    /// Loads the model the configuration names and checks its input matches the kind.
    pub fn new(config: &DetectorConfig) -> anyhow::Result<Self> {
        let model = resolve_model(config.kind, config.model.as_deref())?;
        let session = session_with(&model, config.threads.max(1), &config.session)?;
        let mut spec = config.kind.input_spec();
        if let Some(r) = config.resample {
            spec.resample = r;
        }
        let want = [1, 3, spec.side as i64, spec.side as i64];
        let input_shape = session.inputs().first().and_then(|i| i.dtype().tensor_shape()).map(|s| s.to_vec());
        let fits = input_shape
            .as_deref()
            .is_some_and(|s| s.len() == 4 && s.iter().zip(want).all(|(&got, w)| got == w || got < 0));
        if !fits || session.outputs().is_empty() {
            anyhow::bail!(
                "model {} has input shape {:?}, but a {} model takes {want:?} (wrong --kind or wrong file?)",
                model.display(),
                input_shape.unwrap_or_default(),
                config.kind.name()
            );
        }
        Ok(Self {
            kind: config.kind,
            model,
            config: config.clone(),
            session,
            pre: Preprocessor::new(spec),
            boxes: Vec::with_capacity(256),
        })
    }

    /// The model family.
    pub fn kind(&self) -> ModelKind {
        self.kind
    }

    /// The model file that was loaded.
    pub fn model_path(&self) -> &Path {
        &self.model
    }

    /// The configuration it was made from.
    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// Detects road users in one BGR frame; boxes are in frame pixels, sorted by score.
    pub fn detect(&mut self, frame: &Mat) -> anyhow::Result<&[Candidate]> {
        let mut times = StageTimes::default();
        self.detect_timed(frame, &mut times)
    }

    /// [`detect`](Self::detect), adding each stage's time to `times`.
    pub fn detect_timed(&mut self, frame: &Mat, times: &mut StageTimes) -> anyhow::Result<&[Candidate]> {
        let t0 = Instant::now();
        let mapping = self.pre.run(frame)?;
        let t1 = Instant::now();
        // A new TensorRef per run: cloning one deadlocks in ort rc.15 (NATIVE_DEPS.md).
        let input = ort::value::TensorRef::from_array_view((self.pre.shape(), self.pre.tensor()))
            .map_err(|e| anyhow::anyhow!("input tensor: {e}"))?;
        let outputs = self
            .session
            .run(ort::inputs![input])
            .map_err(|e| anyhow::anyhow!("ONNX Runtime run on {}: {e}", self.model.display()))?;
        let t2 = Instant::now();
        let (shape, values) =
            outputs[0].try_extract_tensor::<f32>().map_err(|e| anyhow::anyhow!("model output is not f32: {e}"))?;
        let side = self.pre.spec().side;
        let th = &self.config.thresholds;
        match self.kind {
            ModelKind::Yolox => decode::decode_yolox(values, shape, side, &mapping, th, &mut self.boxes)?,
            ModelKind::FastestDet => decode::decode_fastestdet(values, shape, side, &mapping, th, &mut self.boxes)?,
        }
        match self.config.nms_mode {
            NmsMode::ClassAware => decode::nms(&mut self.boxes, self.config.nms_iou),
            NmsMode::Agnostic => decode::nms_agnostic(&mut self.boxes, self.config.nms_iou),
        }
        if let Some(iou) = self.config.merge_vehicles_iou {
            decode::merge_vehicle_classes(&mut self.boxes, iou);
        }
        let t3 = Instant::now();
        times.preprocess += t1 - t0;
        times.inference += t2 - t1;
        times.postprocess += t3 - t2;
        Ok(&self.boxes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_model_is_one_line_naming_it() {
        let err = resolve_model(ModelKind::Yolox, Some(Path::new("/nonexistent/m.onnx"))).unwrap_err();
        assert_eq!(err.to_string(), "model file /nonexistent/m.onnx not found");
    }
}
