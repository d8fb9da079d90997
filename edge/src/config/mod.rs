//! The edge runtime's one configuration file (`vibe-edge run --config edge.toml`).
//!
//! Every field has a default except `source.video`; unknown keys are rejected with the file,
//! the line and the dotted key (through [`vibe_shared::formats::config`]). Relative paths are
//! taken from the folder of the configuration file. [`EXAMPLE`] is the commented default that
//! `vibe-edge config --example` prints; a test keeps it parsing to the sections' defaults
//! (apart from the video) so that it never goes stale.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use vibe_shared::error::{FormatError, Result};
use vibe_shared::formats::config::{check_positive, parse_toml_validated, Validate};
use vibe_shared::RoadUserClass;

use crate::detect::{DetectorConfig, ModelKind, ScoreThresholds};

/// The commented default configuration (`vibe-edge config --example`).
pub const EXAMPLE: &str = r#"# vibe-edge runtime configuration (vibe-edge run --config edge.toml).
# Relative paths are read from the folder of this file. Unknown keys are an error.

[source]
# What to read: a video file, a stream URL (rtsp://, http://, ...; reopened with back-off when it
# drops) or a V4L2 camera (/dev/videoN). The only key without a default.
video = "../shared/data/video/vtest.avi"
# Frame size the pipeline runs at; frames of another size are resized once into shared memory.
# 0 = the source's own size (probed at start-up).
width = 0
height = 0
# Process at most this many frames per second, chosen by timestamp (surplus frames are skipped
# evenly and counted); 0 = every frame.
rate_hz = 0.0
# Pace a file at its own frame rate, like a camera (`--realtime` sets it too). Off: a file is
# processed as fast as the stages allow, losslessly (for back-filling recorded video).
realtime = false
# Stop after this many frames (0 = the whole source).
max_frames = 0
# Play a file again from the start when it ends, continuing its frame numbers and clock (for
# soak tests; a stream or camera ignores it).
loop_file = false

[detector]
# Model family: "yolox" (416x416 letterbox) or "fastestdet" (352x352 stretch).
kind = "yolox"
# Model file; "" = the kind's default file from ../shared/models, the checkout's shared folder
# or $VIBE_MODELS.
model = ""
# Minimum score for every class, and per class (car, bus, truck, pedestrian, bicycle).
score = 0.3
class_score = {}
# IoU above which NMS drops the weaker box of one class.
nms_iou = 0.45
# ONNX Runtime intra-op threads.
threads = 2
# Let those threads spin for a moment before they sleep (ONNX Runtime's own default). Off, at a
# camera's rate: half the CPU (10 fps on 2 cores: 46 % of a core instead of 100 %) for ~3 ms more
# detector time per frame; on speeds up back-filling a file as fast as possible.
spin = false

[tracker]
# Camera file (vibe's camera TOML) to track on the ground plane in metres; "" = image space
# (then no trajectory CSV can be written: set export.trajectories = false).
camera = ""
# A track is confirmed after more consecutive overlapping matches than this many seconds hold
# frames (at the stream's tracker rate: 1/3 s is 5 frames at 15 Hz).
confirm_s = 0.3333333333333333
# Seconds a confirmed track may miss before it is deleted.
max_lost_s = 4.0
# Detections scoring below this only continue a confirmed track (ByteTrack's second association,
# IoU >= 0.5) and never start one; 0 = every detection may start a track.
low_score = 0.6
# Report a track's rows from before its confirmation when it is confirmed.
backfill = true
# On the ground plane, a box cut by the image border is not taken for the car: its clipped rows
# are placed on the track's path from its nearest whole box (up to 6 m), as `vibe-edge track` does.
border = true

[appearance]
# The appearance embedder (issue 10): a model file, or a folder of per-family models (one .onnx
# per class family, person and vehicle, as `vibe-train appearance` writes them). When set, the
# detector embeds every frame's detections (one ONNX Runtime batch per family) and the tracker
# uses the embeddings (its appearance stage 1 and gates). "" = off (the default).
model = ""
# ONNX Runtime intra-op threads of each appearance model.
threads = 1
# Largest cosine distance of an appearance match (0 to 2). Unset: the model's vibe.max_cosine
# (its threshold at 1 % false matches; the person model's first), else the tracker's default.
# max_cosine = 0.2

[export]
# Output folder (created if missing): hourly trajectory CSV files, the exporter journal.
dir = "out/edge"
# Confirmed tracks as trajectory CSV (INTERACTION columns, ground-plane metres). Needs
# tracker.camera; the default is true, this example has no camera and so sets false.
trajectories = false
# Image-space tracks as MOTChallenge text, hourly, beside the CSV files (default false).
mot = true
# Every detection the tracker was fed as MOTChallenge detection text (detections-*.txt, hourly:
# frame, -1, box, score, class code), to score another tracker offline on the same input.
mot_detections = false
# Rows are acknowledged (durable) at most this long after they arrive: the data files and the
# journal are fsynced at this interval; 0 = after every batch.
fsync_interval_ms = 1000
# Disk budget (0 = off). The completed hour files may take at most max_disk_gb together: the
# oldest files already shipped to the trainer (a `.shipped` marker beside them) go first, files
# not yet shipped never for this reason. If the filesystem's free space falls below min_free_gb,
# the oldest shipped files go, then the oldest unshipped ones (each logged as a warning and
# counted in vibe_export_deleted_total{reason}). The hour being written is never touched.
max_disk_gb = 0.0
min_free_gb = 0.0

[ship]
# Where completed hour files go (`vibe-edge ship`, and `vibe-edge run` every interval_s): an
# rsync-over-SSH destination "user@host:/folder" or a local folder (a mounted share); "" = off.
# A file is marked shipped (a `.shipped` marker beside it) only after the remote copy's size and
# SHA-256 match; the hour being written (.partial) is never shipped.
dest = ""
# SSH port, private key and known_hosts file ("" = ssh's defaults). The trainer's host key must
# be in known_hosts: it is always checked, and nothing is ever asked on a terminal.
port = 22
identity = ""
known_hosts = ""
# Look for completed files this often while `vibe-edge run` (or `ship --watch`) runs, seconds.
interval_s = 60.0
# Tries per file and pass; the wait between them doubles from backoff_s up to 300 s.
attempts = 5
backoff_s = 2.0
# Give a transfer up after this many seconds without progress (rsync --timeout, ssh's connect
# and keep-alive timeouts).
timeout_s = 60
# Bandwidth limit, kB/s (rsync --bwlimit), so the uplink is not saturated; 0 = none.
bwlimit_kbps = 0

[metrics]
# Prometheus text endpoint (/metrics) and /healthz on this loopback port; 0 = off. In process
# mode the supervisor serves /healthz here and stage N (source 1 .. exporter 4) serves its
# metrics on port + N.
port = 9464
# /healthz answers 503 naming the stage when a running stage has handled nothing for this many
# seconds while its input is live (it holds an item it does not finish, or in threads mode an
# item waits in its queue); 0 = off.
healthz_stall_s = 30.0

[log]
# Messages at this level and above (error, warn, info, debug, trace) go to standard error, one
# line each; under systemd (JOURNAL_STREAM set) without colours or timestamps, which the journal
# adds. RUST_LOG overrides it.
level = "info"

[pipeline]
# "threads": all stages as threads of one process; "processes": each stage its own process
# under a supervisor that restarts a stage that died (`--processes` sets it too).
mode = "threads"
# Prefix of the iceoryx2 service names (<prefix>/frames, /detections, /tracks). Two pipelines
# on one host need different prefixes.
service_prefix = "vibe"
# Frames the detector's queue holds. Real time: when it is full the oldest frame is dropped
# (counted); batch: the source keeps at most this many minus one frames in flight.
frame_buffer = 4
# Detection and track batches each downstream queue holds (drop-oldest, counted).
batch_buffer = 64
# Batch mode: when the detector makes no progress for this long, the source sends anyway.
stall_timeout_ms = 5000
"#;

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeConfig {
    pub source: SourceConfig,
    #[serde(default)]
    pub detector: DetectorSection,
    #[serde(default)]
    pub tracker: TrackerSection,
    #[serde(default)]
    pub appearance: AppearanceSection,
    #[serde(default)]
    pub export: ExportSection,
    #[serde(default)]
    pub ship: ShipSection,
    #[serde(default)]
    pub metrics: MetricsSection,
    #[serde(default)]
    pub log: LogSection,
    #[serde(default)]
    pub pipeline: PipelineSection,
}

/// `[source]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceConfig {
    pub video: String,
    #[serde(default)]
    pub width: u32,
    #[serde(default)]
    pub height: u32,
    #[serde(default)]
    pub rate_hz: f64,
    #[serde(default)]
    pub realtime: bool,
    #[serde(default)]
    pub max_frames: u64,
    #[serde(default)]
    pub loop_file: bool,
}

/// `[detector]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorSection {
    pub kind: String,
    pub model: String,
    pub score: f32,
    pub class_score: BTreeMap<String, f32>,
    pub nms_iou: f64,
    pub threads: usize,
    pub spin: bool,
}

impl Default for DetectorSection {
    fn default() -> Self {
        Self {
            kind: "yolox".into(),
            model: String::new(),
            score: 0.3,
            class_score: BTreeMap::new(),
            nms_iou: crate::detect::DEFAULT_NMS_IOU,
            threads: crate::detect::DEFAULT_THREADS,
            spin: false,
        }
    }
}

/// `[tracker]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerSection {
    pub camera: String,
    pub confirm_s: f64,
    pub max_lost_s: f64,
    pub low_score: f64,
    pub backfill: bool,
    pub border: bool,
}

impl Default for TrackerSection {
    fn default() -> Self {
        let d = crate::track::ViBeConfig::default();
        Self {
            camera: String::new(),
            confirm_s: d.confirm_s,
            max_lost_s: d.max_lost_s,
            low_score: d.low_score,
            backfill: true,
            border: d.border,
        }
    }
}

/// `[appearance]`: the appearance embedder of the detector stage and the tracker's use of it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AppearanceSection {
    /// Model file or folder of per-family models; "" = no appearance.
    pub model: String,
    /// ONNX Runtime intra-op threads per model.
    pub threads: usize,
    /// Override of the models' `vibe.max_cosine`.
    pub max_cosine: Option<f32>,
}

impl Default for AppearanceSection {
    fn default() -> Self {
        Self { model: String::new(), threads: 1, max_cosine: None }
    }
}

/// `[export]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExportSection {
    pub dir: String,
    pub trajectories: bool,
    pub mot: bool,
    pub mot_detections: bool,
    pub fsync_interval_ms: u64,
    pub max_disk_gb: f64,
    pub min_free_gb: f64,
}

impl Default for ExportSection {
    fn default() -> Self {
        Self {
            dir: "out/edge".into(),
            trajectories: true,
            mot: false,
            mot_detections: false,
            fsync_interval_ms: 1000,
            max_disk_gb: 0.0,
            min_free_gb: 0.0,
        }
    }
}

/// `[ship]` (see [`crate::ship`]).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShipSection {
    pub dest: String,
    pub port: u16,
    pub identity: String,
    pub known_hosts: String,
    pub interval_s: f64,
    pub attempts: u32,
    pub backoff_s: f64,
    pub timeout_s: u32,
    pub bwlimit_kbps: u32,
}

impl Default for ShipSection {
    fn default() -> Self {
        Self {
            dest: String::new(),
            port: 22,
            identity: String::new(),
            known_hosts: String::new(),
            interval_s: 60.0,
            attempts: 5,
            backoff_s: 2.0,
            timeout_s: 60,
            bwlimit_kbps: 0,
        }
    }
}

/// `[metrics]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsSection {
    pub port: u16,
    pub healthz_stall_s: f64,
}

impl Default for MetricsSection {
    fn default() -> Self {
        Self { port: 9464, healthz_stall_s: 30.0 }
    }
}

/// `[log]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogSection {
    /// error, warn, info, debug or trace.
    pub level: String,
}

impl Default for LogSection {
    fn default() -> Self {
        Self { level: "info".into() }
    }
}

/// The levels `[log] level` takes.
pub const LOG_LEVELS: [&str; 5] = ["error", "warn", "info", "debug", "trace"];

/// The `[log] level` of a configuration file, read leniently (`None` when the file does not read
/// or parse: the command that loads it reports why).
pub fn log_level(path: &std::path::Path) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    parse(&text, path).ok().map(|l| l.config.log.level.to_ascii_lowercase())
}

/// How the stages run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum StageMode {
    /// All stages as threads of one process.
    #[default]
    Threads,
    /// Each stage its own process, under a supervisor.
    Processes,
}

/// `[pipeline]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineSection {
    pub mode: StageMode,
    pub service_prefix: String,
    pub frame_buffer: usize,
    pub batch_buffer: usize,
    pub stall_timeout_ms: u64,
}

impl Default for PipelineSection {
    fn default() -> Self {
        Self {
            mode: StageMode::Threads,
            service_prefix: "vibe".into(),
            frame_buffer: 4,
            batch_buffer: 64,
            stall_timeout_ms: 5000,
        }
    }
}

impl Validate for EdgeConfig {
    fn validate(&self, source: &Path) -> Result<()> {
        let key = |k: &str, m: String| Err(FormatError::key(source, k, m));
        if self.source.video.trim().is_empty() {
            return key("source.video", "must name a file, a stream URL or /dev/videoN".into());
        }
        if (self.source.width == 0) != (self.source.height == 0) {
            return key("source.width", "width and height must both be 0 or both be set".into());
        }
        if self.source.width > 16384 || self.source.height > 16384 {
            return key("source.width", "frame size must be at most 16384x16384".into());
        }
        if self.source.rate_hz != 0.0 {
            check_positive(source, "source.rate_hz", self.source.rate_hz)?;
        }
        check_positive(source, "tracker.confirm_s", self.tracker.confirm_s)?;
        if !(self.tracker.max_lost_s.is_finite() && self.tracker.max_lost_s >= 0.0) {
            return key(
                "tracker.max_lost_s",
                format!("{} must be a finite number of seconds ≥ 0", self.tracker.max_lost_s),
            );
        }
        if !(self.tracker.low_score.is_finite() && (0.0..=1.0).contains(&self.tracker.low_score)) {
            return key("tracker.low_score", format!("{} must be a score in [0, 1]", self.tracker.low_score));
        }
        if parse_kind(&self.detector.kind).is_none() {
            return key("detector.kind", format!("`{}`: expected \"yolox\" or \"fastestdet\"", self.detector.kind));
        }
        if !(0.0..=1.0).contains(&self.detector.score) {
            return key("detector.score", format!("{} must be in [0, 1]", self.detector.score));
        }
        for (name, t) in &self.detector.class_score {
            let k = format!("detector.class_score.{name}");
            if name.parse::<RoadUserClass>().is_err() {
                return key(&k, format!("unknown class `{name}` (car, bus, truck, pedestrian, bicycle)"));
            }
            if !(0.0..=1.0).contains(t) {
                return key(&k, format!("{t} must be in [0, 1]"));
            }
        }
        if !(0.0..=1.0).contains(&self.detector.nms_iou) {
            return key("detector.nms_iou", format!("{} must be in [0, 1]", self.detector.nms_iou));
        }
        if self.detector.threads == 0 || self.detector.threads > 64 {
            return key("detector.threads", "must be from 1 to 64".into());
        }
        let a = &self.appearance;
        if !a.model.trim().is_empty() {
            let p = Path::new(a.model.trim());
            let p = if p.is_absolute() {
                p.to_path_buf()
            } else {
                std::path::absolute(source)
                    .ok()
                    .and_then(|s| s.parent().map(Path::to_path_buf))
                    .unwrap_or_default()
                    .join(p)
            };
            if !p.exists() {
                return key("appearance.model", format!("{}: no such file or folder", p.display()));
            }
        }
        if a.threads == 0 || a.threads > 64 {
            return key("appearance.threads", "must be from 1 to 64".into());
        }
        if let Some(c) = a.max_cosine {
            if !(c.is_finite() && (0.0..=2.0).contains(&c)) {
                return key("appearance.max_cosine", format!("{c} must be a cosine distance in [0, 2]"));
            }
        }
        if !(self.metrics.healthz_stall_s.is_finite() && self.metrics.healthz_stall_s >= 0.0) {
            return key(
                "metrics.healthz_stall_s",
                format!("{} must be 0 (off) or more seconds", self.metrics.healthz_stall_s),
            );
        }
        if !LOG_LEVELS.contains(&self.log.level.to_ascii_lowercase().as_str()) {
            return key("log.level", format!("{:?} must be one of {}", self.log.level, LOG_LEVELS.join(", ")));
        }
        for (k, v) in [("export.max_disk_gb", self.export.max_disk_gb), ("export.min_free_gb", self.export.min_free_gb)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return key(k, format!("{v} must be 0 (off) or more gigabytes"));
            }
        }
        if self.export.dir.trim().is_empty() {
            return key("export.dir", "must name a folder".into());
        }
        let sh = &self.ship;
        if let Err(m) = crate::ship::Destination::parse(&sh.dest) {
            return key("ship.dest", m);
        }
        if sh.port == 0 {
            return key("ship.port", "must be from 1 to 65535".into());
        }
        check_positive(source, "ship.interval_s", sh.interval_s)?;
        if !(1..=100).contains(&sh.attempts) {
            return key("ship.attempts", format!("{} must be from 1 to 100", sh.attempts));
        }
        if !(sh.backoff_s.is_finite() && (0.0..=300.0).contains(&sh.backoff_s)) {
            return key("ship.backoff_s", format!("{} must be from 0 to 300 seconds", sh.backoff_s));
        }
        if !(1..=3600).contains(&sh.timeout_s) {
            return key("ship.timeout_s", format!("{} must be from 1 to 3600 seconds", sh.timeout_s));
        }
        for (k, v) in [("ship.identity", &sh.identity), ("ship.known_hosts", &sh.known_hosts)] {
            if v.chars().any(|c| c.is_whitespace() || c == '\'' || c == '"') {
                return key(k, "a path without spaces or quotes (ssh's -i and -o take it unquoted)".into());
            }
        }
        if self.export.trajectories && self.tracker.camera.trim().is_empty() {
            return key(
                "export.trajectories",
                "trajectory CSV is in ground-plane metres and needs tracker.camera (or set export.trajectories = false)"
                    .into(),
            );
        }
        if !self.export.trajectories && !self.export.mot && !self.export.mot_detections {
            return key(
                "export.mot",
                "nothing to export: set export.trajectories, export.mot or export.mot_detections".into(),
            );
        }
        let p = &self.pipeline;
        let name_ok = !p.service_prefix.is_empty()
            && p.service_prefix.len() <= 64
            && p.service_prefix.chars().all(|c| c.is_ascii_alphanumeric() || "/_-.".contains(c));
        if !name_ok {
            return key("pipeline.service_prefix", "1 to 64 characters of A-Z a-z 0-9 / _ - .".into());
        }
        if !(2..=64).contains(&p.frame_buffer) {
            return key("pipeline.frame_buffer", "must be from 2 to 64".into());
        }
        if !(1..=4096).contains(&p.batch_buffer) {
            return key("pipeline.batch_buffer", "must be from 1 to 4096".into());
        }
        Ok(())
    }
}

fn parse_kind(s: &str) -> Option<ModelKind> {
    match s {
        "yolox" => Some(ModelKind::Yolox),
        "fastestdet" => Some(ModelKind::FastestDet),
        _ => None,
    }
}

/// A configuration with the paths resolved against the folder of its file.
#[derive(Debug, Clone, PartialEq)]
pub struct Loaded {
    /// The parsed file.
    pub config: EdgeConfig,
    /// The file it came from (absolute).
    pub path: PathBuf,
    /// The folder relative paths are read from.
    pub base: PathBuf,
}

impl Loaded {
    /// A path from the file, relative to its folder; `None` for "".
    pub fn resolve(&self, p: &str) -> Option<PathBuf> {
        let p = p.trim();
        if p.is_empty() {
            return None;
        }
        let path = Path::new(p);
        Some(if path.is_absolute() { path.to_path_buf() } else { self.base.join(path) })
    }

    /// The ship destination's SSH key and known_hosts file, resolved (`None`: ssh's defaults).
    pub fn ship_files(&self) -> (Option<PathBuf>, Option<PathBuf>) {
        (self.resolve(&self.config.ship.identity), self.resolve(&self.config.ship.known_hosts))
    }

    /// The source: a URL or `/dev/videoN` as written, a file resolved against the folder.
    pub fn source_spec(&self) -> crate::source::SourceSpec {
        use crate::source::SourceSpec;
        match SourceSpec::parse(self.config.source.video.trim()) {
            SourceSpec::File(_) => SourceSpec::File(self.resolve(&self.config.source.video).unwrap_or_default()),
            live => live,
        }
    }

    /// The export folder.
    pub fn export_dir(&self) -> PathBuf {
        self.resolve(&self.config.export.dir).unwrap_or_else(|| self.base.clone())
    }

    /// The camera file, if one is configured.
    pub fn camera_path(&self) -> Option<PathBuf> {
        self.resolve(&self.config.tracker.camera)
    }

    /// The appearance model (file or folder), if one is configured.
    pub fn appearance_model(&self) -> Option<PathBuf> {
        self.resolve(&self.config.appearance.model)
    }

    /// The detector's configuration.
    pub fn detector(&self) -> DetectorConfig {
        let d = &self.config.detector;
        let mut thresholds = ScoreThresholds::uniform(d.score);
        for (name, &t) in &d.class_score {
            if let Ok(class) = name.parse::<RoadUserClass>() {
                thresholds.0[usize::from(class.code())] = t;
            }
        }
        DetectorConfig {
            kind: parse_kind(&d.kind).unwrap_or(ModelKind::Yolox),
            model: self.resolve(&d.model),
            thresholds,
            nms_iou: d.nms_iou,
            threads: d.threads.max(1),
            session: crate::detect::SessionOptions {
                config: if d.spin { Vec::new() } else { vec![("session.intra_op.allow_spinning".into(), "0".into())] },
                ..Default::default()
            },
            ..DetectorConfig::default()
        }
    }

    /// The iceoryx2 service name of `suffix` (`frames`, `detections`, `tracks`).
    pub fn service(&self, suffix: &str) -> String {
        service_name(&self.config.pipeline.service_prefix, suffix)
    }
}

/// The iceoryx2 service name of `suffix` under `pipeline.service_prefix` (a trailing `/` of the
/// prefix is dropped).
pub fn service_name(prefix: &str, suffix: &str) -> String {
    format!("{}/{suffix}", prefix.trim_end_matches('/'))
}

/// Parses configuration text; `path` names it in errors and gives the folder of relative paths.
pub fn parse(text: &str, path: &Path) -> Result<Loaded> {
    let config: EdgeConfig = parse_toml_validated(text, path)?;
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let base = abs.parent().map(Path::to_path_buf).unwrap_or_default();
    Ok(Loaded { config, path: abs, base })
}

/// Reads and checks a configuration file.
pub fn load(path: &Path) -> Result<Loaded> {
    let text = std::fs::read_to_string(path).map_err(|e| FormatError::io(path, &e))?;
    parse(&text, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("/etc/vibe/edge.toml")
    }

    #[test]
    fn the_example_parses_to_the_defaults() {
        let mut c = parse(EXAMPLE, p()).expect("example parses").config;
        assert_eq!(c.source.video, "../shared/data/video/vtest.avi");
        // The example only differs from the defaults in the keys that have none.
        c.tracker.camera = String::new();
        assert_eq!(c.detector, DetectorSection::default());
        assert_eq!(c.tracker, TrackerSection::default());
        assert_eq!(c.metrics, MetricsSection::default());
        assert_eq!(c.pipeline, PipelineSection::default());
        assert_eq!(c.appearance, AppearanceSection::default());
        assert_eq!(c.export, ExportSection { trajectories: false, mot: true, ..ExportSection::default() });
    }

    #[test]
    fn the_example_documents_every_key() {
        // Every key of the example is preceded by a comment line (or is in a commented block).
        let lines: Vec<&str> = EXAMPLE.lines().collect();
        for (i, l) in lines.iter().enumerate() {
            if l.contains(" = ") && !l.starts_with('#') {
                assert!(i > 0 && lines[..i].iter().rev().take(8).any(|x| x.starts_with('#')), "undocumented: {l}");
            }
        }
    }

    #[test]
    fn minimal_file_and_relative_paths() {
        let l = parse("[source]\nvideo = \"v.mp4\"\n[tracker]\ncamera = \"cam.toml\"\n", p()).unwrap();
        assert_eq!(l.source_spec(), crate::source::SourceSpec::File("/etc/vibe/v.mp4".into()));
        assert_eq!(l.camera_path(), Some(PathBuf::from("/etc/vibe/cam.toml")));
        assert_eq!(l.export_dir(), PathBuf::from("/etc/vibe/out/edge"));
        assert_eq!(l.service("frames"), "vibe/frames");
        let l = parse("[source]\nvideo = \"rtsp://cam/x\"\n[export]\ntrajectories = false\nmot = true\n", p()).unwrap();
        assert!(l.source_spec().is_live());
    }

    #[test]
    fn unknown_and_bad_keys_name_line_and_key() {
        let e = parse("[source]\nvideo = \"v\"\nfps = 3\n", p()).unwrap_err();
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(3), Some("source.fps")));
        let e = parse("[source]\nvideo = \"v\"\n[tracker]\ncamera = \"c\"\n[detector]\nkind = \"yolo\"\n", p())
            .unwrap_err();
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(6), Some("detector.kind")));
        let e = parse("[source]\nvideo = \"v\"\n", p()).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("export.trajectories"));
        let text = "[source]\nvideo = \"v\"\n[tracker]\ncamera = \"c\"\n[detector]\nclass_score = { lorry = 0.5 }\n";
        let e = parse(text, p()).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("detector.class_score.lorry"));
        let text = "[source]\nvideo = \"v\"\n[tracker]\ncamera = \"c\"\n[metrics]\nhealthz_stall_s = -1.0\n";
        let e = parse(text, p()).unwrap_err();
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(6), Some("metrics.healthz_stall_s")));
        let text = "[source]\nvideo = \"v\"\n[tracker]\ncamera = \"c\"\n[export]\nmin_free_gb = -1.0\n";
        let e = parse(text, p()).unwrap_err();
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(6), Some("export.min_free_gb")));
        let text = "[source]\nvideo = \"v\"\n[tracker]\ncamera = \"c\"\n[log]\nlevel = \"loud\"\n";
        let e = parse(text, p()).unwrap_err();
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(6), Some("log.level")));
        let e = parse("[source]\nvideo = \"v\"\n[pipeline]\nmode = \"fibers\"\n", p()).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("pipeline.mode"));
        let e = parse("", p()).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("source"));
    }

    #[test]
    fn the_appearance_section_is_checked() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("edge.toml");
        let base = "[source]\nvideo = \"v\"\n[export]\ntrajectories = false\nmot = true\n";
        // off by default, and the commented max_cosine of the example is not set
        let l = parse(base, &cfg).unwrap();
        assert_eq!(l.appearance_model(), None);
        assert_eq!(parse(EXAMPLE, &cfg).unwrap().config.appearance.max_cosine, None);
        // a missing model names the field and the line
        let e = parse(&format!("{base}[appearance]\nmodel = \"nope.onnx\"\n"), &cfg).unwrap_err();
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(7), Some("appearance.model")));
        assert!(e.to_string().contains("nope.onnx") && e.to_string().contains("edge.toml"), "{e}");
        // relative to the configuration's folder
        std::fs::write(dir.path().join("person.onnx"), b"x").unwrap();
        let l = parse(&format!("{base}[appearance]\nmodel = \"person.onnx\"\nmax_cosine = 0.3\n"), &cfg).unwrap();
        assert_eq!(l.appearance_model(), Some(dir.path().join("person.onnx")));
        assert_eq!((l.config.appearance.threads, l.config.appearance.max_cosine), (1, Some(0.3)));
        for (bad, field) in [
            ("threads = 0", "appearance.threads"),
            ("max_cosine = 2.5", "appearance.max_cosine"),
            ("max_cosin = 0.2", "appearance.max_cosin"),
        ] {
            let e = parse(&format!("{base}[appearance]\n{bad}\n"), &cfg).unwrap_err();
            assert_eq!(e.location.field.as_deref(), Some(field), "{bad}: {e}");
        }
    }

    #[test]
    fn class_scores_reach_the_detector() {
        let text = "[source]\nvideo = \"v\"\n[tracker]\ncamera = \"c\"\n[detector]\nscore = 0.4\nclass_score = { car = 0.6 }\n";
        let d = parse(text, p()).unwrap().detector();
        assert_eq!(d.thresholds.0[usize::from(RoadUserClass::Car.code())], 0.6);
        assert_eq!(d.thresholds.0[usize::from(RoadUserClass::Bus.code())], 0.4);
    }

    #[test]
    fn ship_keys_are_checked_and_name_their_line() {
        let base = "[source]\nvideo = \"v\"\n[export]\ntrajectories = false\nmot = true\n[ship]\n";
        let l = parse(&format!("{base}dest = \"vibe@trainer:/srv/box\"\nidentity = \"k/id\"\n"), p()).unwrap();
        assert_eq!(l.ship_files(), (Some(PathBuf::from("/etc/vibe/k/id")), None));
        for (text, key) in [
            ("dest = \"trainer:\"\n", "ship.dest"),
            ("port = 0\n", "ship.port"),
            ("attempts = 0\n", "ship.attempts"),
            ("backoff_s = -1.0\n", "ship.backoff_s"),
            ("timeout_s = 0\n", "ship.timeout_s"),
            ("interval_s = 0.0\n", "ship.interval_s"),
            ("known_hosts = \"a b\"\n", "ship.known_hosts"),
            ("retries = 3\n", "ship.retries"),
        ] {
            let e = parse(&format!("{base}{text}"), p()).unwrap_err();
            assert_eq!(e.location.field.as_deref(), Some(key), "{text}");
            if key != "ship.interval_s" {
                assert_eq!(e.location.line, Some(7), "{text}: {e}");
            }
        }
    }

    #[test]
    fn spinning_is_off_unless_asked_for() {
        let base = "[source]\nvideo = \"v\"\n[export]\ntrajectories = false\nmot = true\n";
        let off = parse(base, p()).unwrap().detector().session.config;
        assert_eq!(off, [("session.intra_op.allow_spinning".to_string(), "0".to_string())]);
        let on = parse(&format!("{base}[detector]\nspin = true\n"), p()).unwrap().detector().session.config;
        assert!(on.is_empty());
    }
}
