//! The four stages of the edge pipeline, each a loop over iceoryx2 ports. The same function
//! runs a stage as a thread of `vibe-edge run` or as its own process (`vibe-edge stage NAME`):
//! every stage makes its own node and opens the services by name.
//!
//! Flow control:
//! - **real time** (a live source, or `--realtime`): nothing ever waits for a consumer. Every
//!   queue is bounded and overflows drop-oldest (iceoryx2's safe overflow): the detector takes
//!   frames in order, so a short stall (one slow inference) is absorbed by the `frame_buffer`
//!   queue and costs latency, not frames; only a detector slower than the camera for longer
//!   loses the oldest frames. Every drop is counted from the gaps in the publishers' sequence
//!   numbers.
//! - **batch** (a file without `--realtime`): the source keeps at most `frame_buffer - 1` frames
//!   ahead of the detector's progress (the `progress` service) and at most `batch_buffer / 2`
//!   ahead of the exporter's (`exported`: an fsync stall of the exporter must not overflow the
//!   tracks queue), so a file is processed as fast as the detector runs and losslessly. When
//!   the detector or the exporter makes no progress for
//!   `stall_timeout_ms` (it died and is being restarted) the source sends on; what is lost in a
//!   dead stage's queue is counted downstream.
//!
//! Every stage waits for its consumer to connect before it handles its first item, and at the
//! end of the stream passes an end marker down and waits (up to [`LINGER`]) until its consumer
//! has disconnected, so no queued item is lost at shutdown.

use std::ffi::c_void;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSub;
use opencv::core::{Mat, Size, CV_8UC3};
use opencv::prelude::*;

use crate::config::Loaded;
use crate::source::pace::RatePacer;
use crate::source::{SourceError, SourceSpec, VideoSource};
use crate::telemetry::{Metrics, StageState, STAGES};
use crate::track::{FrameTracker, ImageSpace, Projector, ViBeConfig, ViBeTracker};
use crate::wire::{
    BatchHeader, DetectionBatch, DetectionMsg, FrameHeader, TrackBatch, TrackMsg, FLAG_END, FLAG_LIVE, MAX_TRACKS,
};
use vibe_shared::RoadUserClass;

mod detector;
mod exporter;
mod ports;
mod settings;
mod source;
#[cfg(test)]
mod tests;
mod tracker;

pub use detector::ground_point;
pub use ports::{node, stream_id};
pub use tracker::{step_over_gap, tracker_clock};

use detector::detector;
use detector::load_camera;
use exporter::exporter;
use ports::{batch_service, frames_service, linger, wait_until, Gaps, Ice, Svc};
use settings::{DetectorSettings, EmbedderSettings, ExporterSettings, Ports, SourceSettings, TrackerSettings};
use source::source;
use tracker::tracker;

/// Set (by SIGUSR1 in a stage process, see `supervisor`) when the stage before this one has
/// finished its stream: once the input queue is empty, nothing more can come, so the stage ends
/// the stream itself (a stage restarted late would otherwise wait for an end marker that was
/// lost with its predecessor).
pub static UPSTREAM_FINISHED: AtomicBool = AtomicBool::new(false);

fn upstream_finished() -> bool {
    UPSTREAM_FINISHED.load(Ordering::Relaxed)
}

/// Longest wait at the end of the stream for the consumer to take the last items.
pub const LINGER: Duration = Duration::from_secs(30);
/// Poll interval of an idle stage.
const IDLE: Duration = Duration::from_micros(500);

/// The stages by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Source,
    Detector,
    Tracker,
    Exporter,
}

impl Stage {
    /// All four, in pipeline order.
    pub const ALL: [Stage; 4] = [Stage::Source, Stage::Detector, Stage::Tracker, Stage::Exporter];

    /// The name used on the command line and in metrics.
    pub fn name(self) -> &'static str {
        STAGES[self as usize]
    }

    /// The stage of a name.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|st| st.name() == s)
    }
}

/// What every stage gets. Each stage resolves its own typed settings from `config` once, when
/// it starts ([`run_stage`]); the loops never read the file's sections.
#[derive(Clone)]
pub struct StageContext {
    /// The configuration.
    pub config: Arc<Loaded>,
    /// Real-time mode (see the module documentation); a live source is always real time.
    pub realtime: bool,
    /// Metrics of this process.
    pub metrics: Arc<Metrics>,
    /// Set to stop every stage of this process (Ctrl-C, or a failed stage).
    pub stop: Arc<AtomicBool>,
    /// Progress bar of a file (hidden when not on a terminal).
    pub progress: indicatif::ProgressBar,
    /// The stage before this one has already finished its stream (a stage restarted after
    /// that): pass the end marker on at once instead of waiting for input that cannot come.
    pub upstream_done: bool,
    /// A hook around each item of the detector, tracker and exporter loops (tests); `None` in
    /// the runtime.
    pub item_probe: Option<ItemProbe>,
    /// Set by the source stage when a file ended before the frame count it declares (truncated
    /// or corrupt): the run delivers every good frame, then reports this as `detect` does.
    pub ended_early: Arc<std::sync::Mutex<Option<String>>>,
}

impl StageContext {
    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

fn wall_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// A Mat header over `len` bytes at `data` (no copy): `rows × cols` BGR pixels.
///
/// # Safety
/// `data` must point at `rows × cols × 3` bytes that outlive the Mat.
unsafe fn mat_over(rows: i32, cols: i32, data: *mut c_void) -> anyhow::Result<Mat> {
    Ok(unsafe { Mat::new_rows_cols_with_data_unsafe_def(rows, cols, CV_8UC3, data)? })
}

/// Runs one stage until the end of the stream, an error, or the stop flag.
pub fn run_stage(stage: Stage, ctx: &StageContext) -> anyhow::Result<()> {
    ctx.metrics.set_stall_timeout(Duration::from_secs_f64(ctx.config.config.metrics.healthz_stall_s));
    ctx.metrics.set_state(stage as usize, StageState::Running);
    let (cfg, ports) = (&ctx.config, Ports::of(&ctx.config));
    let result = if ctx.upstream_done && stage != Stage::Source {
        finish_without_input(stage, ctx, &ports)
    } else {
        match stage {
            Stage::Source => source(ctx, &ports, &SourceSettings::of(cfg)),
            Stage::Detector => detector(ctx, &ports, &DetectorSettings::of(cfg)),
            Stage::Tracker => TrackerSettings::of(cfg).and_then(|s| tracker(ctx, &ports, &s)),
            Stage::Exporter => exporter(ctx, &ports, &ExporterSettings::of(cfg)),
        }
    };
    let state = if result.is_ok() { StageState::Finished } else { StageState::Failed };
    ctx.metrics.set_state(stage as usize, state);
    result.map_err(|e| anyhow::anyhow!("{}: {e:#}", stage.name()))
}

/// Publish one end-of-stream batch `end` on `service` as node `node_name`, once `downstream` has
/// subscribed, and linger until it has read it.
fn send_end<T: std::fmt::Debug + ZeroCopySend + 'static>(
    ctx: &StageContext,
    ports: &Ports,
    node_name: &str,
    service: &str,
    downstream: &str,
    end: T,
) -> anyhow::Result<()> {
    let node = node(node_name)?;
    let svc = batch_service::<T>(&node, ports, service)?;
    let publisher = svc.publisher_builder().create().ice(format!("{service} publisher"))?;
    if !wait_until(ctx, &node, downstream, || svc.dynamic_config().number_of_subscribers() > 0) {
        return Ok(());
    }
    publisher.send_copy(end).ice("send the end marker")?;
    linger(ctx, &node, || svc.dynamic_config().number_of_subscribers());
    Ok(())
}

/// A stage restarted after its upstream finished: complete the stream downstream.
fn finish_without_input(stage: Stage, ctx: &StageContext, ports: &Ports) -> anyhow::Result<()> {
    tracing::info!(stage = stage.name(), "upstream finished before this start; passing the end on");
    match stage {
        Stage::Source => Ok(()),
        Stage::Detector => send_end(
            ctx,
            ports,
            "detector",
            "detections",
            "the tracker",
            DetectionBatch { header: BatchHeader::end(0, 0, 0, 0), ..DetectionBatch::default() },
        ),
        Stage::Tracker => {
            let end = TrackBatch { header: BatchHeader::end(0, 0, 0, 0), ..TrackBatch::default() };
            send_end(ctx, ports, "tracker", "tracks", "the exporter", end)
        }
        Stage::Exporter => {
            let s = ExporterSettings::of(&ctx.config);
            crate::export::Exporter::open(&s.dir, s.options)?.finish()
        }
    }
}

/// What a stage with an empty input queue does next ([`idle`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Idle {
    /// Waited one poll interval: look at the queue again.
    Again,
    /// The stage before has finished its stream and nothing more can come: end it here.
    UpstreamDone,
    /// Stopped (Ctrl-C, a failed stage, or the node's wait failed): the stop flag is now set.
    Stop,
}

/// The empty-queue step every receiving stage shares: end the stream when the upstream stage
/// has finished it, stop when told to (setting the stop flag for the other stages), else wait
/// one poll interval.
fn idle(ctx: &StageContext, node: &Node<Svc>) -> Idle {
    if upstream_finished() {
        return Idle::UpstreamDone;
    }
    if ctx.stopped() || node.wait(IDLE).is_err() {
        ctx.stop.store(true, Ordering::Relaxed);
        return Idle::Stop;
    }
    Idle::Again
}

/// What a stage loop does after one item.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Flow {
    /// Take the next item.
    Next,
    /// The stream ended.
    End,
}

/// A hook around each item a stage handles (a frame, a batch): it must call the work exactly
/// once. Tests use it to count what the per-item work allocates (see tests/pipeline_alloc.rs).
pub type ItemProbe = Arc<dyn Fn(Stage, &mut dyn FnMut()) + Send + Sync>;

/// Runs one item's work, through the context's [`ItemProbe`] when there is one.
fn item<T>(ctx: &StageContext, stage: Stage, work: impl FnOnce() -> T) -> T {
    match ctx.item_probe.as_ref() {
        None => work(),
        Some(probe) => {
            let (mut work, mut out) = (Some(work), None);
            probe(stage, &mut || {
                if let Some(w) = work.take() {
                    out = Some(w());
                }
            });
            out.expect("an item probe must run the item's work")
        }
    }
}
