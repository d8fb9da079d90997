//! The edge pipeline: source → detector → tracker → exporter, joined by iceoryx2 services
//! (names as in ARCHITECTURE.md, under a configurable prefix):
//!
//! | service | payload |
//! |---|---|
//! | `<prefix>/frames` | [`messages::FrameHeader`] + BGR pixel slice, loaned from shared memory |
//! | `<prefix>/detections` | one [`messages::DetectionBatch`] per frame |
//! | `<prefix>/tracks` | one [`messages::TrackBatch`] per frame |
//! | `<prefix>/progress` | the detector's last finished frame (`u64`): batch-mode flow control |
//! | `<prefix>/exported` | the exporter's last written frame (`u64`): batch-mode flow control |
//!
//! [`stages`] holds the stage loops; [`run_threads`] runs all four as threads of this process;
//! `crate::supervisor` runs them as processes.

pub mod bench;
pub mod messages;
pub mod stages;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::config::Loaded;
use crate::metrics::Metrics;
use stages::{run_stage, Stage, StageContext};

/// Service carrying frames (header + pixels loaned from shared memory).
pub const FRAMES_SERVICE: &str = "vibe/frames";
/// Service carrying one [`messages::DetectionBatch`] per frame.
pub const DETECTIONS_SERVICE: &str = "vibe/detections";
/// Service carrying one [`messages::TrackBatch`] per frame.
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
}

/// Checks what a run needs before any stage starts, so a missing model or camera is one clear
/// line and not a stage failing later.
pub fn preflight(config: &Loaded) -> anyhow::Result<()> {
    let d = config.detector();
    crate::detect::resolve_model(d.kind, d.model.as_deref())?;
    if let Some(cam) = config.camera_path() {
        vibe_shared::formats::camera::read_camera(&cam)?;
    }
    if let crate::source::SourceSpec::File(p) = config.source_spec() {
        if !p.is_file() {
            anyhow::bail!("video {}: file not found (source.video in {})", p.display(), config.path.display());
        }
    }
    Ok(())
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
    Ok(RunReport { frames: metrics.frames_in.get(), elapsed: started.elapsed(), summary: metrics.summary() })
}
