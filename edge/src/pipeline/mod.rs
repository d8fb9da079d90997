//! The edge pipeline: source → detector → tracker → exporter, joined by iceoryx2 services
//! (names as in ARCHITECTURE.md, under a configurable prefix):
//!
//! | service | payload |
//! |---|---|
//! | `<prefix>/frames` | [`crate::wire::FrameHeader`] + BGR pixel slice, loaned from shared memory |
//! | `<prefix>/detections` | one [`crate::wire::DetectionBatch`] per frame, with the frame's appearance embeddings when `[appearance]` is set |
//! | `<prefix>/tracks` | one [`crate::wire::TrackBatch`] per frame |
//! | `<prefix>/progress` | the detector's last finished frame (`u64`): batch-mode flow control |
//! | `<prefix>/exported` | the exporter's last written frame (`u64`): batch-mode flow control |
//!
//! With `[appearance]` the detector stage embeds each frame's detections right after detection
//! (crops cut from the frame in shared memory, one ONNX Runtime batch per class family, timed as
//! `vibe_embedder_seconds`) into the batch's embedding block, and the tracker stage passes the
//! block, read in place, to `ViBeTracker::update_with_features` with the `feature_dim` and
//! `max_cosine` of [`appearance_setup`]; its matches by stage are `vibe_tracker_matches_total`.
//!
//! [`stages`] holds the stage loops; [`run_threads`] runs all four as threads of this process;
//! `crate::supervisor` runs them as processes.

pub mod bench;
pub mod stages;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::config::Loaded;
use crate::telemetry::Metrics;
use stages::{run_stage, Stage, StageContext};

/// Service carrying frames (header + pixels loaned from shared memory).
pub const FRAMES_SERVICE: &str = "vibe/frames";
/// Service carrying one [`crate::wire::DetectionBatch`] per frame.
pub const DETECTIONS_SERVICE: &str = "vibe/detections";
/// Service carrying one [`crate::wire::TrackBatch`] per frame.
pub const TRACKS_SERVICE: &str = "vibe/tracks";

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// Frames the source published.
    pub frames: u64,
    /// Wall time of the run.
    pub elapsed: Duration,
    /// Per-stage summary lines.
    pub summary: String,
    /// Why the video file ended before its declared frame count, if it did (every good frame
    /// was processed and exported first).
    pub ended_early: Option<String>,
}

/// What the `[appearance]` section comes to, read from the model files: the tracker's
/// `feature_dim` and `max_cosine`, and where the threshold came from.
#[derive(Debug, Clone, PartialEq)]
pub struct AppearanceSetup {
    /// The model file or folder.
    pub model: PathBuf,
    /// Floats per embedding (at most [`crate::wire::MAX_EMBEDDING_DIM`]).
    pub dim: usize,
    /// The tracker's largest cosine distance of an appearance match.
    pub max_cosine: f32,
    /// Where `max_cosine` came from, for the log: the configuration key, a model's
    /// `vibe.max_cosine`, or the tracker's default.
    pub max_cosine_from: String,
    /// The class families that have a model (`person`, `vehicle`).
    pub families: Vec<&'static str>,
}

/// Loads the configured appearance models once to check them (metadata, embedding length
/// against the batch's block) and to read the tracker's settings; `None` without
/// `[appearance]`. Errors name the configuration file and the key.
pub fn appearance_setup(config: &Loaded) -> anyhow::Result<Option<AppearanceSetup>> {
    let Some(model) = config.appearance_model() else { return Ok(None) };
    // the key's line, when the file can be read again
    let text = std::fs::read_to_string(&config.path).unwrap_or_default();
    let bad = |key: &str, m: String| {
        vibe_shared::formats::config::add_line(vibe_shared::FormatError::key(&config.path, key, m), &text)
    };
    let embedder =
        crate::appearance::Embedder::load(&model, 1, 1).map_err(|e| bad("appearance.model", format!("{e:#}")))?;
    let dim = embedder.dim();
    if dim > crate::wire::MAX_EMBEDDING_DIM {
        return Err(bad(
            "appearance.model",
            format!(
                "{} gives {dim}-float embeddings; a detection batch carries at most {} (MAX_EMBEDDING_DIM)",
                model.display(),
                crate::wire::MAX_EMBEDDING_DIM
            ),
        )
        .into());
    }
    let (max_cosine, max_cosine_from) = match (config.config.appearance.max_cosine, embedder.max_cosine()) {
        (Some(c), _) => (c, format!("appearance.max_cosine of {}", config.path.display())),
        (None, Some((c, info))) => (c, format!("vibe.max_cosine of {}", info.path.display())),
        (None, None) => (
            crate::track::ViBeConfig::default().max_cosine,
            "the tracker's default (the model carries no vibe.max_cosine)".into(),
        ),
    };
    let families = embedder.models().map(|m| m.family.name()).collect();
    Ok(Some(AppearanceSetup { model, dim, max_cosine, max_cosine_from, families }))
}

/// Checks what a run needs before any stage starts (`run`, and `config --check`), so a missing
/// model, camera or video is one clear line, not a stage failing later. Returns the appearance
/// setup it loaded ([`appearance_setup`]).
pub fn preflight(config: &Loaded) -> anyhow::Result<Option<AppearanceSetup>> {
    let d = config.detector();
    crate::detect::resolve_model(d.kind, d.model.as_deref())?;
    let appearance = appearance_setup(config)?;
    if let Some(cam) = config.camera_path() {
        vibe_shared::formats::camera::read_camera(&cam)
            .map_err(|e| anyhow::anyhow!("{e} (tracker.camera in {})", config.path.display()))?;
    }
    if let crate::source::SourceSpec::File(p) = config.source_spec() {
        if !p.is_file() {
            anyhow::bail!("video {}: file not found (source.video in {})", p.display(), config.path.display());
        }
    }
    Ok(appearance)
}

/// Runs the four stages as threads of this process until the source ends (or `stop` is set).
/// A stage that fails stops the others; the first error is returned, naming the stage.
pub fn run_threads(
    config: Arc<Loaded>,
    realtime: bool,
    metrics: Arc<Metrics>,
    stop: Arc<AtomicBool>,
    progress: indicatif::ProgressBar,
) -> anyhow::Result<RunReport> {
    preflight(&config)?;
    let started = Instant::now();
    let ctx = StageContext {
        config,
        realtime,
        metrics: Arc::clone(&metrics),
        stop: Arc::clone(&stop),
        progress,
        upstream_done: false,
        item_probe: None,
        ended_early: Default::default(),
    };
    // consumers first, so each producer finds its consumer connected
    let handles: Vec<_> = Stage::ALL
        .iter()
        .rev()
        .map(|&stage| {
            let ctx = ctx.clone();
            std::thread::Builder::new().name(stage.name().into()).spawn(move || {
                let r = run_stage(stage, &ctx);
                if r.is_err() {
                    ctx.stop.store(true, Ordering::Relaxed);
                }
                r
            })
        })
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("cannot start a stage thread: {e}"))?;
    let mut first_error = None;
    for h in handles {
        match h.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                tracing::error!("{e:#}");
                first_error.get_or_insert(e);
            }
            Err(_) => {
                first_error.get_or_insert(anyhow::anyhow!("a stage thread panicked"));
            }
        }
    }
    if let Some(e) = first_error {
        return Err(e);
    }
    let ended_early = ctx.ended_early.lock().ok().and_then(|slot| slot.clone());
    Ok(RunReport {
        frames: metrics.frames_in.get(),
        elapsed: started.elapsed(),
        summary: metrics.summary(),
        ended_early,
    })
}
