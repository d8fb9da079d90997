//! What each stage reads from the configuration, resolved once when the stage starts: a stage
//! loop sees its own typed settings and the ports, never the whole file.

use super::*;
use crate::detect::DetectorConfig;
use crate::export::ExportOptions;
use std::path::PathBuf;

/// The services every stage opens: their names and queue depths.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct Ports {
    /// `pipeline.service_prefix`.
    prefix: String,
    /// Frames a subscriber of the frames service may hold queued.
    pub frame_buffer: usize,
    /// Batches a subscriber of a batch service may hold queued.
    pub batch_buffer: usize,
}

impl Ports {
    pub(super) fn of(cfg: &Loaded) -> Self {
        let p = &cfg.config.pipeline;
        Self { prefix: p.service_prefix.clone(), frame_buffer: p.frame_buffer, batch_buffer: p.batch_buffer }
    }

    /// The iceoryx2 service name of `suffix`.
    pub(super) fn service(&self, suffix: &str) -> String {
        crate::config::service_name(&self.prefix, suffix)
    }
}

/// The source stage's settings.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct SourceSettings {
    pub spec: SourceSpec,
    /// The size frames are published at (`source.width` × `source.height`); `None`: as decoded.
    pub size: Option<(i32, i32)>,
    /// `source.rate_hz` (0: every frame).
    pub rate_hz: f64,
    /// `source.max_frames` (0: no limit).
    pub max_frames: u64,
    /// `source.loop_file`.
    pub loop_file: bool,
    /// `source.realtime`: pace a file like a camera (a live source always is).
    pub realtime: bool,
    /// Batch mode: frames the source may run ahead of the detector (`frame_buffer - 1`, ≥ 1).
    pub window: u64,
    /// Batch mode: frames the exporter may fall behind (`batch_buffer / 2`, ≥ 2; an fsync stall
    /// must not overflow the tracks queue).
    pub export_window: u64,
    /// `pipeline.stall_timeout_ms`.
    pub stall: Duration,
    /// Where the exporter keeps its watermark (resuming a file).
    pub export_dir: PathBuf,
}

impl SourceSettings {
    pub(super) fn of(cfg: &Loaded) -> Self {
        let (sc, p) = (&cfg.config.source, &cfg.config.pipeline);
        Self {
            spec: cfg.source_spec(),
            size: (sc.width > 0).then_some((sc.width as i32, sc.height as i32)),
            rate_hz: sc.rate_hz,
            max_frames: sc.max_frames,
            loop_file: sc.loop_file,
            realtime: sc.realtime,
            window: p.frame_buffer.saturating_sub(1).max(1) as u64,
            export_window: (p.batch_buffer / 2).max(2) as u64,
            stall: Duration::from_millis(p.stall_timeout_ms),
            export_dir: cfg.export_dir(),
        }
    }
}

/// The appearance embedder the detector runs.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct EmbedderSettings {
    /// `appearance.model`, resolved.
    pub model: PathBuf,
    /// `appearance.threads` (≥ 1).
    pub threads: usize,
}

/// The detector stage's settings.
#[derive(Debug, Clone)]
pub(super) struct DetectorSettings {
    pub detector: DetectorConfig,
    /// The camera file (`tracker.camera`), for the detections' ground points.
    pub camera: Option<PathBuf>,
    pub embedder: Option<EmbedderSettings>,
    /// Subscribers to wait for: the tracker, and the exporter when it writes the detections.
    pub consumers: usize,
    /// The configuration file, named in errors about its keys.
    pub config_path: PathBuf,
}

impl DetectorSettings {
    pub(super) fn of(cfg: &Loaded) -> Self {
        Self {
            detector: cfg.detector(),
            camera: cfg.camera_path(),
            embedder: cfg
                .appearance_model()
                .map(|model| EmbedderSettings { model, threads: cfg.config.appearance.threads.max(1) }),
            consumers: 1 + usize::from(cfg.config.export.mot_detections),
            config_path: cfg.path.clone(),
        }
    }
}

/// The tracker stage's settings.
#[derive(Debug, Clone)]
pub(super) struct TrackerSettings {
    /// The ViBe tracker's settings (`[tracker]`, and the appearance model's dimension and
    /// cosine gate when one is configured); the frame rate is set per stream.
    pub vibe: ViBeConfig,
    /// `tracker.camera`: track on the ground plane through it.
    pub camera: Option<PathBuf>,
    /// `source.rate_hz`, for the tracker's clock.
    pub rate_hz: f64,
}

impl TrackerSettings {
    /// Reads the appearance model's dimension (an error names the key).
    pub(super) fn of(cfg: &Loaded) -> anyhow::Result<Self> {
        let mut vibe = tracker::vibe_config(&cfg.config.tracker);
        if let Some(a) = crate::pipeline::appearance_setup(cfg)? {
            vibe.feature_dim = a.dim;
            vibe.max_cosine = a.max_cosine;
            tracing::info!(
                model = %a.model.display(),
                feature_dim = a.dim,
                max_cosine = a.max_cosine,
                from = %a.max_cosine_from,
                "tracker uses appearance"
            );
        }
        Ok(Self { vibe, camera: cfg.camera_path(), rate_hz: cfg.config.source.rate_hz })
    }
}

/// The exporter stage's settings.
#[derive(Debug, Clone)]
pub(super) struct ExporterSettings {
    pub options: ExportOptions,
    pub dir: PathBuf,
}

impl ExporterSettings {
    pub(super) fn of(cfg: &Loaded) -> Self {
        Self { options: ExportOptions::from_section(&cfg.config.export), dir: cfg.export_dir() }
    }
}
