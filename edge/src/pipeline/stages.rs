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
use crate::metrics::{Metrics, StageState, STAGES};
use crate::source::pace::RatePacer;
use crate::source::{SourceError, SourceSpec, VideoSource};
use crate::track::{FrameTracker, ImageSpace, Projector, ViBeConfig, ViBeTracker};
use crate::wire::{DetectionBatch, DetectionMsg, FrameHeader, TrackBatch, TrackMsg, FLAG_END, FLAG_LIVE, MAX_TRACKS};
use vibe_shared::RoadUserClass;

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

/// What every stage gets.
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

    fn realtime(&self) -> bool {
        self.realtime || self.config.config.source.realtime || self.config.source_spec().is_live()
    }
}

type Svc = ipc::Service;

fn wall_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// The error of an iceoryx2 call, naming what failed. `what` is formatted only on failure (a
/// `&'static str` on the per-item paths: nothing is allocated when the call succeeds).
fn ice<E: std::fmt::Debug, W: std::fmt::Display>(what: W) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow::anyhow!("iceoryx2: {what}: {e:?}")
}

/// A node of this stage; dead nodes of earlier runs (a killed stage) are cleaned up first, so
/// a restarted stage can take their place.
pub fn node(stage: &str) -> anyhow::Result<Node<Svc>> {
    let name = NodeName::new(&format!("vibe-{stage}")).map_err(ice(format!("node name for {stage}")))?;
    let node = NodeBuilder::new().name(&name).create::<Svc>().map_err(ice(format!("node for {stage}")))?;
    let cleaned = node.try_cleanup_dead_nodes();
    if cleaned.cleanups > 0 || cleaned.failed_cleanups > 0 {
        tracing::info!(
            stage,
            cleaned = cleaned.cleanups,
            failed = cleaned.failed_cleanups,
            "cleaned up dead iceoryx2 nodes"
        );
    }
    Ok(node)
}

fn service_name(name: &str) -> anyhow::Result<ServiceName> {
    ServiceName::new(name).map_err(ice(format!("service name {name}")))
}

/// The frames service: `[u8]` pixels with a [`FrameHeader`].
pub fn frames_service(node: &Node<Svc>, cfg: &Loaded) -> anyhow::Result<PubSub<Svc, [u8], FrameHeader>> {
    let name = cfg.service("frames");
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<[u8]>()
        .user_header::<FrameHeader>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(cfg.config.pipeline.frame_buffer)
        // two: the detector swaps to a newer frame while it still holds the older one
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .max_publishers(2)
        .max_subscribers(4)
        .open_or_create()
        .map_err(ice(format!("service {name}")))
}

fn batch_service<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    cfg: &Loaded,
    suffix: &str,
) -> anyhow::Result<PubSub<Svc, T, ()>> {
    let name = cfg.service(suffix);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(cfg.config.pipeline.batch_buffer)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .max_publishers(2)
        .max_subscribers(4)
        .open_or_create()
        .map_err(ice(format!("service {name}")))
}

/// Identity of a source stream: for a file, a hash of its absolute path and size (the same
/// file gives the same stream, so an interrupted run resumes); for a live source, the start
/// time.
pub fn stream_id(spec: &SourceSpec) -> u64 {
    match spec {
        SourceSpec::File(p) => {
            let abs = std::path::absolute(p).unwrap_or_else(|_| p.clone());
            let len = std::fs::metadata(p).map_or(0, |m| m.len());
            let mut key = abs.to_string_lossy().into_owned().into_bytes();
            key.extend_from_slice(&len.to_le_bytes());
            crate::export::fnv1a64(&key).max(1)
        }
        _ => wall_ns().max(1),
    }
}

/// Waits until `ready` holds, the stop flag is set (false), or a termination signal arrives.
fn wait_until(ctx: &StageContext, node: &Node<Svc>, what: &str, mut ready: impl FnMut() -> bool) -> bool {
    let started = Instant::now();
    let mut told = false;
    while !ready() {
        if ctx.stopped() || node.wait(Duration::from_millis(2)).is_err() {
            ctx.stop.store(true, Ordering::Relaxed);
            return false;
        }
        if !told && started.elapsed() > Duration::from_secs(5) {
            tracing::info!("still waiting for {what}");
            told = true;
        }
    }
    true
}

/// Waits (up to [`LINGER`]) until a service has no subscriber left: the consumer took the end
/// marker and closed.
fn linger(ctx: &StageContext, node: &Node<Svc>, subscribers: impl Fn() -> usize) {
    let until = Instant::now() + LINGER;
    while subscribers() > 0 && Instant::now() < until && !ctx.stopped() {
        if node.wait(Duration::from_millis(2)).is_err() {
            break;
        }
    }
}

/// Counts the items lost between two sequence numbers of one publisher.
#[derive(Debug, Default)]
struct Gaps {
    origin: u128,
    last: Option<u32>,
}

impl Gaps {
    fn lost(&mut self, origin: u128, seq: u32) -> u64 {
        let lost = match self.last {
            Some(last) if origin == self.origin && seq > last => u64::from(seq - last - 1),
            _ => 0,
        };
        self.origin = origin;
        self.last = Some(seq);
        lost
    }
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
    let result = if ctx.upstream_done && stage != Stage::Source {
        finish_without_input(stage, ctx)
    } else {
        match stage {
            Stage::Source => source(ctx),
            Stage::Detector => detector(ctx),
            Stage::Tracker => tracker(ctx),
            Stage::Exporter => exporter(ctx),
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
    node_name: &str,
    service: &str,
    downstream: &str,
    end: T,
) -> anyhow::Result<()> {
    let node = node(node_name)?;
    let svc = batch_service::<T>(&node, &ctx.config, service)?;
    let publisher = svc.publisher_builder().create().map_err(ice(format!("{service} publisher")))?;
    if !wait_until(ctx, &node, downstream, || svc.dynamic_config().number_of_subscribers() > 0) {
        return Ok(());
    }
    publisher.send_copy(end).map_err(ice("send the end marker"))?;
    linger(ctx, &node, || svc.dynamic_config().number_of_subscribers());
    Ok(())
}

/// A stage restarted after its upstream finished: complete the stream downstream.
fn finish_without_input(stage: Stage, ctx: &StageContext) -> anyhow::Result<()> {
    let cfg = &ctx.config;
    tracing::info!(stage = stage.name(), "upstream finished before this start; passing the end on");
    match stage {
        Stage::Source => Ok(()),
        Stage::Detector => send_end(
            ctx,
            "detector",
            "detections",
            "the tracker",
            DetectionBatch { flags: FLAG_END, ..DetectionBatch::default() },
        ),
        Stage::Tracker => {
            send_end(ctx, "tracker", "tracks", "the exporter", TrackBatch { flags: FLAG_END, ..TrackBatch::default() })
        }
        Stage::Exporter => {
            let options = crate::export::ExportOptions::from_section(&cfg.config.export);
            crate::export::Exporter::open(&cfg.export_dir(), options)?.finish()
        }
    }
}

fn source(ctx: &StageContext) -> anyhow::Result<()> {
    let cfg = &ctx.config;
    let sc = &cfg.config.source;
    let spec = cfg.source_spec();
    let live = spec.is_live();
    let realtime = ctx.realtime();
    let mut video = VideoSource::open_spec(&spec)?;
    let (sw, sh) = video.size();
    let (w, h) = if sc.width > 0 { (sc.width as i32, sc.height as i32) } else { (sw, sh) };
    let bytes = w as usize * h as usize * 3;
    let stream = stream_id(&spec);
    let fps = video.fps();
    let declared = video.declared_frames();
    let node = node("source")?;
    let frames = frames_service(&node, cfg)?;
    let publisher = frames
        .publisher_builder()
        .initial_max_slice_len(bytes)
        .allocation_strategy(AllocationStrategy::Static)
        .create()
        .map_err(ice("frames publisher"))?;
    let progress_service = batch_service::<u64>(&node, cfg, "progress")?;
    let progress = progress_service.subscriber_builder().create().map_err(ice("progress subscriber"))?;
    let exported_service = batch_service::<u64>(&node, cfg, "exported")?;
    let exported = exported_service.subscriber_builder().create().map_err(ice("exported subscriber"))?;
    // Resume an interrupted run of the same file after the exporter's watermark.
    let resume_after = match (live, crate::export::read_watermark(&cfg.export_dir())) {
        (false, Some(c)) if c.stream == stream => Some(c.frame),
        _ => None,
    };
    if let Some(f) = resume_after {
        tracing::info!(frame = f, "resuming after the exporter's last durable frame");
    }
    let mut pacer = if sc.rate_hz > 0.0 { RatePacer::new(sc.rate_hz) } else { None };
    let m = &ctx.metrics;
    let dropped_rate = Metrics::counter(&m.frames_dropped, "reason", "rate");
    let no_consumer = Metrics::counter(&m.frames_dropped, "reason", "no_consumer");
    let stage_time = Metrics::histogram(&m.stage_latency, "source");
    ctx.progress.set_length(declared);
    tracing::info!(source = %spec.name().display(), width = w, height = h, fps, declared, realtime, "source open");

    if !wait_until(ctx, &node, "the detector to connect", || frames.dynamic_config().number_of_subscribers() > 0) {
        return Ok(());
    }
    let window = cfg.config.pipeline.frame_buffer.saturating_sub(1).max(1) as u64;
    let stall = Duration::from_millis(cfg.config.pipeline.stall_timeout_ms);
    // the exporter may fall this far behind before the source waits (an fsync stall must not
    // overflow the tracks queue in batch mode)
    let export_window = (cfg.config.pipeline.batch_buffer / 2).max(2) as u64;
    let mut done: Option<u64> = None; // newest frame the detector finished
    let mut written: Option<u64> = None; // newest frame the exporter wrote
    let mut last_progress = Instant::now();
    let mut private = Mat::default();
    let mut seq: u32 = 0;
    let mut sent: u64 = 0;
    let mut last_sent: Option<u64> = None;
    let mut last_read: Option<u64> = None;
    let (mut index_offset, mut ts_offset_ms, mut last_ts_ms) = (0u64, 0.0f64, 0.0f64);
    let started = Instant::now();
    let mut first_ts: Option<f64> = None;
    let flags = if live { FLAG_LIVE } else { 0 };
    let base_ns = if live { wall_ns() } else { 0 };
    loop {
        if ctx.stopped() || (sc.max_frames > 0 && last_read.is_some_and(|l| l + 1 >= sc.max_frames)) {
            break;
        }
        // batch mode: stay at most `window` frames ahead of the detector
        if !realtime {
            loop {
                while let Ok(Some(s)) = progress.receive() {
                    done = Some(done.map_or(*s.payload(), |d| d.max(*s.payload())));
                    last_progress = Instant::now();
                }
                while let Ok(Some(s)) = exported.receive() {
                    written = Some(written.map_or(*s.payload(), |d| d.max(*s.payload())));
                    last_progress = Instant::now();
                }
                let behind = |by: Option<u64>| match (last_sent, by) {
                    (None, _) => 0,
                    (Some(_), None) => sent,
                    (Some(l), Some(d)) => l.saturating_sub(d),
                };
                let (ahead, unexported) = (behind(done), behind(written));
                if (ahead < window && unexported < export_window) || ctx.stopped() {
                    break;
                }
                if last_progress.elapsed() > stall {
                    tracing::warn!(ahead, unexported, "the detector or the exporter made no progress; sending on");
                    last_progress = Instant::now();
                    break;
                }
                if node.wait(IDLE).is_err() {
                    ctx.stop.store(true, Ordering::Relaxed);
                    break;
                }
            }
        }
        let t0 = Instant::now();
        let mut sample = publisher.loan_slice_uninit(bytes).map_err(ice("loan a frame"))?;
        let ptr = sample.payload_mut().as_mut_ptr() as *mut c_void;
        // SAFETY: the sample holds `bytes` = h × w × 3 bytes and outlives `shm`.
        let mut shm = unsafe { mat_over(h, w, ptr)? };
        let direct = (sw, sh) == (w, h);
        m.begin(Stage::Source as usize);
        let read = if direct { video.read_into(&mut shm) } else { video.read_into(&mut private) };
        m.idle(Stage::Source as usize);
        let mut info = match read {
            Ok(Some(info)) => info,
            Ok(None) if sc.loop_file && !live && last_read.is_some() => {
                // play the file again, continuing its frame numbers and clock
                let period = if fps > 0.0 { 1000.0 / fps } else { 0.0 };
                index_offset = last_read.map_or(0, |l| l + 1);
                ts_offset_ms = last_ts_ms + period;
                video = VideoSource::open_spec(&spec)?;
                continue;
            }
            Ok(None) => break,
            Err(e @ SourceError::Truncated { .. }) => {
                eprintln!("warning: {e}");
                if let Ok(mut slot) = ctx.ended_early.lock() {
                    *slot = Some(e.to_string());
                }
                break;
            }
            Err(e) => return Err(e.into()),
        };
        if !direct || !std::ptr::eq(shm.data() as *const c_void, ptr) {
            // another size (configured, or the stream changed): resize into the sample
            let from = if direct { &shm } else { &private };
            // SAFETY: as above.
            let mut dst = unsafe { mat_over(h, w, ptr)? };
            opencv::imgproc::resize(from, &mut dst, Size::new(w, h), 0.0, 0.0, opencv::imgproc::INTER_LINEAR)?;
        }
        info.index += index_offset;
        info.timestamp_ms += ts_offset_ms;
        last_ts_ms = info.timestamp_ms;
        ctx.progress.inc(1);
        last_read = Some(info.index);
        if resume_after.is_some_and(|r| info.index <= r) {
            continue;
        }
        if let Some(p) = pacer.as_mut() {
            if !p.admit(info.timestamp_ms) {
                dropped_rate.inc();
                continue;
            }
        }
        let decoded = t0.elapsed();
        if realtime && !live {
            // pace a file like a camera
            let first = *first_ts.get_or_insert(info.timestamp_ms);
            let due = Duration::from_secs_f64(((info.timestamp_ms - first) / 1e3).max(0.0));
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        let t1 = Instant::now();
        let header = sample.user_header_mut();
        *header = FrameHeader {
            frame: info.index,
            timestamp_ns: if live {
                base_ns + (info.timestamp_ms * 1e6) as u64
            } else {
                (info.timestamp_ms * 1e6) as u64
            },
            sent_ns: wall_ns(),
            stream,
            declared_frames: declared,
            width: w as u32,
            height: h as u32,
            flags,
            seq,
            frame_rate_mhz: FrameHeader::rate_mhz(fps),
            _reserved: 0,
        };
        drop(shm);
        // SAFETY: every byte was written by the decoder or the resize above.
        let sample = unsafe { sample.assume_init() };
        let receivers = sample.send().map_err(ice("send a frame"))?;
        if receivers == 0 {
            no_consumer.inc();
        }
        m.handed_on(Stage::Source as usize);
        seq = seq.wrapping_add(1);
        sent += 1;
        last_sent = Some(info.index);
        m.frames_in.inc();
        // decode (into shared memory) and hand-off; not the real-time wait
        let dt = (decoded + t1.elapsed()).as_secs_f64();
        stage_time.observe(dt);
        m.latency_log[0].record(dt);
    }
    drop(progress);
    drop(exported);
    // the end marker
    let mut sample = publisher.loan_slice_uninit(0).map_err(ice("loan the end marker"))?;
    *sample.user_header_mut() =
        FrameHeader { stream, flags: flags | FLAG_END, seq, sent_ns: wall_ns(), ..Default::default() };
    // SAFETY: an empty slice has nothing to initialise.
    unsafe { sample.assume_init() }.send().map_err(ice("send the end marker"))?;
    ctx.progress.finish_and_clear();
    tracing::info!(frames = sent, "source finished");
    linger(ctx, &node, || frames.dynamic_config().number_of_subscribers());
    Ok(())
}

/// The ground point (m) of a detection as the tracker places it: [`anchor_for`] its class (a
/// pedestrian's when unknown) through the camera; NaN when the box does not reach the ground
/// (above the horizon, behind the camera, a non-finite box).
///
/// [`anchor_for`]: crate::track::run::anchor_for
pub fn ground_point(camera: &vibe_calib::Camera, bbox: &vibe_shared::BBox, class: Option<RoadUserClass>) -> [f32; 2] {
    let class = class.unwrap_or(RoadUserClass::Pedestrian);
    match camera.box_to_ground(bbox, class, crate::track::run::anchor_for(class)) {
        Ok(g) if g.x.is_finite() && g.y.is_finite() => [g.x as f32, g.y as f32],
        _ => [f32::NAN; 2],
    }
}

/// The camera of the configuration, if one is configured.
fn load_camera(cfg: &Loaded) -> anyhow::Result<Option<vibe_calib::Camera>> {
    match cfg.camera_path() {
        Some(path) => Ok(Some(vibe_calib::Camera::from_file(&vibe_shared::formats::camera::read_camera(&path)?))),
        None => Ok(None),
    }
}

fn detector(ctx: &StageContext) -> anyhow::Result<()> {
    let cfg = &ctx.config;
    let mut det = crate::detect::Detector::new(&cfg.detector())?;
    let camera = load_camera(cfg)?;
    // the appearance embedder: crops of the frame in shared memory, one batch per family
    let mut embedder = match cfg.appearance_model() {
        Some(path) => {
            let threads = cfg.config.appearance.threads.max(1);
            let e = crate::appearance::Embedder::load(&path, threads, crate::wire::MAX_DETECTIONS)
                .map_err(|e| vibe_shared::FormatError::key(&cfg.path, "appearance.model", format!("{e:#}")))?;
            if e.dim() > crate::wire::MAX_EMBEDDING_DIM {
                anyhow::bail!(
                    "{}: appearance.model gives {}-float embeddings, a batch carries at most {}",
                    cfg.path.display(),
                    e.dim(),
                    crate::wire::MAX_EMBEDDING_DIM
                );
            }
            let families: Vec<&str> = e.models().map(|m| m.family.name()).collect();
            tracing::info!(model = %path.display(), dim = e.dim(), threads, ?families, "appearance embedder loaded");
            Some(e)
        }
        None => None,
    };
    let mut to_embed: Vec<vibe_shared::Detection> = Vec::with_capacity(crate::wire::MAX_DETECTIONS);
    let mut embed_times = crate::appearance::EmbedTimes::default();
    let mut embed_failed = false;
    let node = node("detector")?;
    let frames = frames_service(&node, cfg)?;
    let dets = batch_service::<DetectionBatch>(&node, cfg, "detections")?;
    let progress_service = batch_service::<u64>(&node, cfg, "progress")?;
    let progress = progress_service.publisher_builder().create().map_err(ice("progress publisher"))?;
    let publisher = dets.publisher_builder().create().map_err(ice("detections publisher"))?;
    // the tracker, and the exporter when it writes the detections too
    let consumers = 1 + usize::from(cfg.config.export.mot_detections);
    if !wait_until(ctx, &node, "the tracker to connect", || dets.dynamic_config().number_of_subscribers() >= consumers)
    {
        return Ok(());
    }
    let subscriber: Subscriber<Svc, [u8], FrameHeader> = frames
        .subscriber_builder()
        .buffer_size(cfg.config.pipeline.frame_buffer)
        .create()
        .map_err(ice("frames subscriber"))?;
    let m = &ctx.metrics;
    let dropped = Metrics::counter(&m.frames_dropped, "reason", "queue_full");
    let stage_time = Metrics::histogram(&m.stage_latency, "detector");
    let since_source = Metrics::histogram(&m.pipeline_latency, "detector");
    let mut gaps = Gaps::default();
    let mut times = crate::detect::StageTimes::default();
    let mut seq: u32 = 0;
    let mut last = FrameHeader::default();
    loop {
        let Some(sample) = subscriber.receive().map_err(ice("receive a frame"))? else {
            if upstream_finished() {
                break;
            }
            if ctx.stopped() || node.wait(IDLE).is_err() {
                ctx.stop.store(true, Ordering::Relaxed);
                return Ok(());
            }
            continue;
        };
        let flow = item(ctx, Stage::Detector, || -> anyhow::Result<Flow> {
            let t0 = Instant::now();
            m.begin(Stage::Detector as usize);
            let header = *sample.user_header();
            let origin = sample.header().publisher_id().value();
            dropped.inc_by(gaps.lost(origin, header.seq));
            last = header;
            if header.flags & FLAG_END != 0 {
                return Ok(Flow::End);
            }
            let payload = sample.payload();
            if payload.len() < header.pixel_bytes() || header.width == 0 {
                tracing::warn!(frame = header.frame, "frame sample smaller than its header says; skipped");
                m.idle(Stage::Detector as usize);
                return Ok(Flow::Next);
            }
            // SAFETY: the payload holds height × width × 3 bytes and lives until `sample` drops;
            // OpenCV only reads through this header (the preprocessor resizes from it).
            let mat = unsafe { mat_over(header.height as i32, header.width as i32, payload.as_ptr() as *mut c_void)? };
            let before = times;
            let boxes = det.detect_timed(&mat, &mut times)?;
            let spent = (times.preprocess + times.inference + times.postprocess)
                - (before.preprocess + before.inference + before.postprocess);
            m.detector_seconds.observe(spent.as_secs_f64());
            let mut out = publisher.loan_uninit().map_err(ice("loan a detection batch"))?;
            DetectionBatch::init_zeroed(out.payload_mut());
            // SAFETY: initialised (to the default batch) just above.
            let mut out = unsafe { out.assume_init() };
            let batch = out.payload_mut();
            batch.clear(header.frame, header.timestamp_ns);
            batch.flags = header.flags;
            batch.seq = seq;
            batch.frame_rate_mhz = header.frame_rate_mhz;
            batch.stream = header.stream;
            batch.sent_ns = header.sent_ns;
            for b in boxes {
                let mut msg = DetectionMsg::new(b.bbox, b.score, Some(b.class));
                if let Some(camera) = camera.as_ref() {
                    msg.ground = ground_point(camera, &b.bbox, Some(b.class));
                }
                batch.push(msg);
            }
            if let Some(e) = embedder.as_mut() {
                let t = Instant::now();
                to_embed.clear();
                to_embed.extend(batch.as_slice().iter().map(|d| vibe_shared::Detection {
                    frame: 0,
                    bbox: d.bbox(),
                    score: f64::from(d.score),
                    class: d.class(),
                    ground: None,
                }));
                let dim = e.dim();
                match e.embed_timed(&mat, &to_embed, &mut embed_times) {
                    Ok(features) => {
                        batch.set_embeddings(dim, features);
                    }
                    // this frame goes on without appearance (the tracker then uses IOU and
                    // distance only); said once, not every frame
                    Err(err) if !embed_failed => {
                        tracing::warn!(frame = header.frame, "appearance embedder failed: {err:#}");
                        embed_failed = true;
                    }
                    Err(_) => {}
                }
                let dt = t.elapsed().as_secs_f64();
                m.embedder_seconds.observe(dt);
                m.embedder_log.record(dt);
            }
            drop(mat);
            drop(sample);
            out.send().map_err(ice("send detections"))?;
            let _ = progress.send_copy(header.frame);
            m.handed_on(Stage::Detector as usize);
            seq = seq.wrapping_add(1);
            let dt = t0.elapsed().as_secs_f64();
            stage_time.observe(dt);
            m.latency_log[1].record(dt);
            since_source.observe(wall_ns().saturating_sub(header.sent_ns) as f64 * 1e-9);

            Ok(Flow::Next)
        })?;
        if flow == Flow::End {
            break;
        }
    }
    drop(subscriber);
    if embedder.is_some() {
        let (n, _, _) = m.embedder_log.summary();
        let per = |d: Duration| if n == 0 { 0.0 } else { d.as_secs_f64() * 1e3 / n as f64 };
        tracing::info!(
            frames = n,
            cut_ms = per(embed_times.cut),
            run_ms = per(embed_times.run),
            "appearance embedder per frame: cutting the crops, ONNX Runtime"
        );
    }
    let mut out = publisher.loan_uninit().map_err(ice("loan the end marker"))?;
    DetectionBatch::init_zeroed(out.payload_mut());
    // SAFETY: initialised just above.
    let mut out = unsafe { out.assume_init() };
    let end = out.payload_mut();
    end.flags = last.flags | FLAG_END;
    end.stream = last.stream;
    end.seq = seq;
    end.frame = last.frame;
    out.send().map_err(ice("send the end marker"))?;
    linger(ctx, &node, || dets.dynamic_config().number_of_subscribers());
    Ok(())
}

/// The source's frame rate when the batches do not carry it: the file's declared rate, else
/// 15 Hz.
fn fallback_rate(cfg: &Loaded) -> f64 {
    match cfg.source_spec() {
        spec @ SourceSpec::File(_) => VideoSource::open_spec(&spec).map(|v| v.fps()).ok().filter(|&f| f > 0.0),
        _ => None,
    }
    .unwrap_or(crate::source::pace::DEFAULT_RATE_HZ)
}

fn tracker(ctx: &StageContext) -> anyhow::Result<()> {
    let cfg = &ctx.config;
    let t = &cfg.config.tracker;
    let mut vibe =
        ViBeConfig { confirm_s: t.confirm_s, max_lost_s: t.max_lost_s, backfill: t.backfill, ..ViBeConfig::default() };
    if let Some(a) = super::appearance_setup(cfg)? {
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
    // one tracker per stream, at the stream's tracker rate
    let at = |rate: f64| ViBeConfig { frame_rate: rate, ..vibe };
    match load_camera(cfg)? {
        Some(camera) => track_loop(ctx, |rate| ViBeTracker::new(at(rate), crate::track::run::camera_ground(&camera))),
        None => track_loop(ctx, |rate| ViBeTracker::new(at(rate), ImageSpace)),
    }
}

/// The tracker's clock for a source of `source_fps` frames a second paced to `rate_hz` (0: not
/// paced): its rate (Hz: one `update` a tick) and the source frames a tick spans. Paced, the
/// tracker ticks at the paced rate, so the frames pacing skips on purpose are inside a tick
/// (the filters predict over them in one step, and a tentative track is not deleted for a frame
/// nobody looked at); otherwise a tick is one source frame.
pub fn tracker_clock(source_fps: f64, rate_hz: f64) -> (f64, f64) {
    if rate_hz > 0.0 && rate_hz < source_fps {
        (rate_hz, source_fps / rate_hz)
    } else {
        (source_fps, 1.0)
    }
}

/// The tracker stage's loop; `make(rate)` makes the tracker of a stream at `rate` updates a
/// second.
fn track_loop<P: Projector>(ctx: &StageContext, make: impl Fn(f64) -> ViBeTracker<P>) -> anyhow::Result<()> {
    let cfg = &ctx.config;
    let node = node("tracker")?;
    let dets = batch_service::<DetectionBatch>(&node, cfg, "detections")?;
    let tracks = batch_service::<TrackBatch>(&node, cfg, "tracks")?;
    let publisher = tracks.publisher_builder().create().map_err(ice("tracks publisher"))?;
    if !wait_until(ctx, &node, "the exporter to connect", || tracks.dynamic_config().number_of_subscribers() > 0) {
        return Ok(());
    }
    let subscriber = dets
        .subscriber_builder()
        .buffer_size(cfg.config.pipeline.batch_buffer)
        .create()
        .map_err(ice("detections subscriber"))?;
    let m = &ctx.metrics;
    let dropped = Metrics::counter(&m.batches_dropped, "stage", "tracker");
    let stage_time = Metrics::histogram(&m.stage_latency, "tracker");
    let since_source = Metrics::histogram(&m.pipeline_latency, "tracker");
    let fallback_fps = fallback_rate(cfg);
    let (rate, mut tick) = tracker_clock(fallback_fps, cfg.config.source.rate_hz);
    let mut tracker = make(rate);
    // past this many empty frames every track is deleted: more steps change nothing
    let mut max_gap_steps = u64::from(tracker.config().max_missed()) + 1;
    let mut gaps = Gaps::default();
    let matches = crate::metrics::MATCH_STAGES.map(|s| Metrics::counter(&m.tracker_matches, "stage", s));
    let mut counted = [0u64; 3];
    let mut told_mismatch = false;
    let mut detections: Vec<vibe_shared::Detection> = Vec::with_capacity(crate::wire::MAX_DETECTIONS);
    // capture times of recent frames, for the rows a track had before its confirmation
    let mut times = [(u64::MAX, 0u64); 128];
    let mut stream = 0u64;
    let mut last_frame: Option<u64> = None;
    let mut seq: u32 = 0;
    let mut end = TrackBatch::default();
    loop {
        let Some(sample) = subscriber.receive().map_err(ice("receive detections"))? else {
            if upstream_finished() {
                end.stream = stream;
                end.frame = last_frame.unwrap_or(0);
                break;
            }
            if ctx.stopped() || node.wait(IDLE).is_err() {
                ctx.stop.store(true, Ordering::Relaxed);
                return Ok(());
            }
            continue;
        };
        let flow = item(ctx, Stage::Tracker, || -> anyhow::Result<Flow> {
            let t0 = Instant::now();
            m.begin(Stage::Tracker as usize);
            let batch: &DetectionBatch = sample.payload();
            let sent_ns = batch.sent_ns;
            dropped.inc_by(gaps.lost(sample.header().publisher_id().value(), batch.seq));
            if batch.flags & FLAG_END != 0 {
                end.flags = batch.flags;
                end.stream = batch.stream;
                end.frame = batch.frame;
                return Ok(Flow::End);
            }
            if batch.stream != stream {
                // a new stream (the first, or a new source): a fresh tracker on its clock
                let fps = FrameHeader::rate_hz(batch.frame_rate_mhz).unwrap_or(fallback_fps);
                let (rate, t) = tracker_clock(fps, cfg.config.source.rate_hz);
                tick = t;
                tracker = make(rate);
                max_gap_steps = u64::from(tracker.config().max_missed()) + 1;
                counted = [0; 3];
                stream = batch.stream;
                last_frame = None;
            }
            if last_frame.is_some_and(|l| batch.frame <= l) {
                // a restarted source re-sends frames this tracker has seen
                m.idle(Stage::Tracker as usize);
                return Ok(Flow::Next);
            }
            if let Some(l) = last_frame {
                m.tracker_gap_frames.inc_by(step_over_gap(&mut tracker, l, batch.frame, tick, max_gap_steps));
            }
            last_frame = Some(batch.frame);
            times[(batch.frame % times.len() as u64) as usize] = (batch.frame, batch.timestamp_ns);
            let mot_frame = u32::try_from(batch.frame + 1).unwrap_or(u32::MAX);
            detections.clear();
            detections.extend(batch.as_slice().iter().map(|d| vibe_shared::Detection {
                frame: mot_frame,
                bbox: d.bbox(),
                score: f64::from(d.score),
                class: d.class(),
                ground: None,
            }));
            let dim = tracker.config().feature_dim;
            let features = batch.features().filter(|_| dim > 0);
            if features.is_some() && batch.embedding_dim as usize != dim && !told_mismatch {
                tracing::warn!(
                    batch = batch.embedding_dim,
                    tracker = dim,
                    "the detector's embeddings have another length than the tracker's: tracking without them"
                );
                told_mismatch = true;
            }
            let rows = match features {
                Some(f) => tracker.update_with_features(mot_frame, &detections, f),
                None => tracker.update(mot_frame, &detections),
            };
            let mut out =
                publisher.loan_uninit().map_err(ice("loan a track batch"))?.write_payload(TrackBatch::default());
            let tb = out.payload_mut();
            tb.frame = batch.frame;
            tb.timestamp_ns = batch.timestamp_ns;
            tb.flags = batch.flags;
            tb.seq = seq;
            tb.stream = batch.stream;
            tb.sent_ns = batch.sent_ns;
            let mut confirmed = 0i64;
            for r in rows.iter().take(MAX_TRACKS + 1) {
                let frame = u64::from(r.frame.saturating_sub(1));
                let (f, ts) = times[(frame % times.len() as u64) as usize];
                confirmed += i64::from(frame == batch.frame);
                let g = r.ground.map_or([f32::NAN; 2], |g| [g.x as f32, g.y as f32]);
                let v = r.velocity.map_or([f32::NAN; 2], |(x, y)| [x as f32, y as f32]);
                tb.push(TrackMsg {
                    id: r.id,
                    class: r.class.map_or(crate::wire::NO_CLASS, |c| c.code()),
                    _pad: [0; 3],
                    bbox: [r.bbox.x as f32, r.bbox.y as f32, r.bbox.w as f32, r.bbox.h as f32],
                    ground: g,
                    velocity: v,
                    frame,
                    timestamp_ns: if f == frame { ts } else { batch.timestamp_ns },
                });
            }
            m.tracks_confirmed.set(confirmed);
            m.track_rows.inc_by(u64::from(tb.len));
            let now = tracker.stage_counts();
            for ((c, n), was) in matches.iter().zip(now).zip(&mut counted) {
                c.inc_by(n.saturating_sub(*was));
                *was = n;
            }
            drop(sample);
            out.send().map_err(ice("send tracks"))?;
            m.handed_on(Stage::Tracker as usize);
            seq = seq.wrapping_add(1);
            let dt = t0.elapsed().as_secs_f64();
            stage_time.observe(dt);
            m.latency_log[2].record(dt);
            since_source.observe(wall_ns().saturating_sub(sent_ns) as f64 * 1e-9);

            Ok(Flow::Next)
        })?;
        if flow == Flow::End {
            break;
        }
    }
    drop(subscriber);
    end.flags |= FLAG_END;
    end.seq = seq;
    publisher.send_copy(end).map_err(ice("send the end marker"))?;
    linger(ctx, &node, || tracks.dynamic_config().number_of_subscribers());
    Ok(())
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

/// Advances `tracker` over the ticks (of `tick` source frames, see [`tracker_clock`]) between
/// the frames `last` and `next` (0-based source frames) that never reached it — dropped on the
/// way, or the whole tick skipped — as [`FrameTracker::skip`]s, so its predictions move on and
/// its confirmed tracks count the misses as a tracker that saw every tick would (a tentative
/// track is not deleted for a frame nobody saw). At most `max_steps`
/// ticks are stepped (beyond the tracker's longest miss, more change nothing). What those steps
/// report is dropped: a row of a frame nobody saw is a prediction, not an observation. Returns
/// the ticks missed.
pub fn step_over_gap(tracker: &mut impl FrameTracker, last: u64, next: u64, tick: f64, max_steps: u64) -> u64 {
    let span = next.saturating_sub(last);
    let tick = if tick.is_finite() && tick >= 1.0 { tick } else { 1.0 };
    let missed = ((span as f64 / tick).round() as u64).saturating_sub(1);
    for i in 1..=missed.min(max_steps) {
        // the missed ticks' frames, evenly between the two seen ones
        let frame = last + (i as f64 * span as f64 / (missed + 1) as f64).round() as u64;
        tracker.skip(u32::try_from(frame + 1).unwrap_or(u32::MAX));
    }
    missed
}

fn exporter(ctx: &StageContext) -> anyhow::Result<()> {
    let cfg = &ctx.config;
    let options = crate::export::ExportOptions::from_section(&cfg.config.export);
    let dir = cfg.export_dir();
    let mut exporter = crate::export::Exporter::open(&dir, options)?;
    if let Some(c) = exporter.committed() {
        tracing::info!(dir = %dir.display(), frame = c.frame, rows = c.rows, "exporter recovered its journal");
    }
    let node = node("exporter")?;
    let tracks = batch_service::<TrackBatch>(&node, cfg, "tracks")?;
    let exported_service = batch_service::<u64>(&node, cfg, "exported")?;
    let exported = exported_service.publisher_builder().create().map_err(ice("exported publisher"))?;
    // the detections of each frame, for the optional detections file: subscribed before the
    // tracks (the detector waits for this subscriber too), kept until their frame's tracks come
    let det_subscriber = if options.mot_detections {
        let dets = batch_service::<DetectionBatch>(&node, cfg, "detections")?;
        Some(
            dets.subscriber_builder()
                .buffer_size(cfg.config.pipeline.batch_buffer)
                .create()
                .map_err(ice("detections subscriber"))?,
        )
    } else {
        None
    };
    let mut pending = DetectionRing::new(if options.mot_detections { cfg.config.pipeline.batch_buffer } else { 0 });
    let subscriber = tracks
        .subscriber_builder()
        .buffer_size(cfg.config.pipeline.batch_buffer)
        .create()
        .map_err(ice("tracks subscriber"))?;
    let m = &ctx.metrics;
    let dropped = Metrics::counter(&m.batches_dropped, "stage", "exporter");
    let stage_time = Metrics::histogram(&m.stage_latency, "exporter");
    let since_source = Metrics::histogram(&m.pipeline_latency, "exporter");
    let mut gaps = Gaps::default();
    let mut acked = 0u64;
    loop {
        let Some(sample) = subscriber.receive().map_err(ice("receive tracks"))? else {
            exporter.tick()?;
            if upstream_finished() {
                tracing::info!("the tracker finished and the queue is empty: completing the files");
                return exporter.finish();
            }
            if ctx.stopped() || node.wait(IDLE).is_err() {
                ctx.stop.store(true, Ordering::Relaxed);
                exporter.commit()?;
                return Ok(());
            }
            continue;
        };
        let flow = item(ctx, Stage::Exporter, || -> anyhow::Result<Flow> {
            let t0 = Instant::now();
            m.begin(Stage::Exporter as usize);
            let origin = sample.header().publisher_id().value();
            let batch: &TrackBatch = sample.payload();
            dropped.inc_by(gaps.lost(origin, batch.seq));
            if let Some(d) = det_subscriber.as_ref() {
                while let Some(s) = d.receive().map_err(ice("receive detections"))? {
                    pending.insert(s.payload());
                }
            }
            exporter.push_with_detections(batch, pending.take(batch.stream, batch.frame), origin)?;
            let _ = exported.send_copy(batch.frame);
            m.handed_on(Stage::Exporter as usize);
            let s = exporter.stats();
            m.rows_acked.inc_by(s.acked_rows - acked);
            acked = s.acked_rows;
            m.rows_pending.set(s.pending_rows as i64);
            m.exporter_lag.set(exporter.lag_seconds());
            if batch.flags & FLAG_END != 0 {
                let s = exporter.stats();
                tracing::info!(
                    rows = s.acked_rows,
                    skipped_batches = s.skipped_batches,
                    files = s.files_completed,
                    no_ground = s.no_ground,
                    "exporter finished"
                );
                return Ok(Flow::End);
            }
            let dt = t0.elapsed().as_secs_f64();
            stage_time.observe(dt);
            m.latency_log[3].record(dt);
            let e2e = wall_ns().saturating_sub(batch.sent_ns) as f64 * 1e-9;
            since_source.observe(e2e);
            m.e2e_log.record(e2e);

            Ok(Flow::Next)
        })?;
        if flow == Flow::End {
            return Ok(());
        }
    }
}

/// Detection batches waiting for their frame's track batch (the exporter's detections file):
/// a fixed ring indexed by frame, allocated once.
struct DetectionRing {
    slots: Vec<DetectionBatch>,
}

impl DetectionRing {
    fn new(capacity: usize) -> Self {
        Self { slots: vec![DetectionBatch { stream: 0, frame: u64::MAX, ..DetectionBatch::default() }; capacity] }
    }

    fn insert(&mut self, batch: &DetectionBatch) {
        if batch.flags & FLAG_END != 0 || self.slots.is_empty() {
            return;
        }
        let n = self.slots.len() as u64;
        self.slots[(batch.frame % n) as usize] = *batch;
    }

    /// The batch of `frame` of `stream`, if it is here.
    fn take(&self, stream: u64, frame: u64) -> Option<&DetectionBatch> {
        if self.slots.is_empty() {
            return None;
        }
        let n = self.slots.len() as u64;
        Some(&self.slots[(frame % n) as usize]).filter(|b| b.frame == frame && b.stream == stream)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_count_lost_items_per_publisher() {
        let mut g = Gaps::default();
        assert_eq!(g.lost(1, 0), 0);
        assert_eq!(g.lost(1, 1), 0);
        assert_eq!(g.lost(1, 5), 3);
        // a restarted publisher starts again at 0: not a loss
        assert_eq!(g.lost(2, 0), 0);
        assert_eq!(g.lost(2, 2), 1);
    }

    fn camera(rotation: &str, translation: &str) -> vibe_calib::Camera {
        let text = format!(
            "[image]\nwidth = 768\nheight = 576\n[intrinsics]\nfx = 800.0\nfy = 800.0\ncx = 384.0\ncy = 288.0\n\
             [pose]\nrotation = {rotation}\ntranslation = {translation}\n"
        );
        let file = vibe_shared::formats::camera::parse_camera(&text, std::path::Path::new("cam.toml")).unwrap();
        vibe_calib::Camera::from_file(&file)
    }

    #[test]
    fn detections_get_the_trackers_ground_point() {
        use crate::track::run::camera_ground;
        use vibe_shared::BBox;
        // 20 m up, looking straight down: image centre = the origin, 800 px = 20 m
        let down = camera("[[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]", "[0.0, 0.0, 20.0]");
        let person = BBox::new(374.0, 248.0, 20.0, 40.0); // feet at the image centre
        let g = ground_point(&down, &person, Some(RoadUserClass::Pedestrian));
        assert!(g[0].abs() < 1e-4 && g[1].abs() < 1e-4, "{g:?}");
        // the same point the tracker's projector locates, for every class and unknown
        for class in [Some(RoadUserClass::Pedestrian), Some(RoadUserClass::Car), Some(RoadUserClass::Bicycle), None] {
            let b = BBox::new(500.0, 100.0, 60.0, 50.0);
            let d = vibe_shared::Detection { frame: 1, bbox: b, score: 0.9, class, ground: None };
            let located = camera_ground(&down).locate(&d).unwrap().position;
            let g = ground_point(&down, &b, class);
            assert!((f64::from(g[0]) - located[0]).abs() < 1e-4 && (f64::from(g[1]) - located[1]).abs() < 1e-4);
        }
        // a camera 5 m up looking at the horizon: a box whose feet are above the horizon line
        // (v < cy) does not reach the ground
        let level = camera("[[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]", "[0.0, 5.0, 0.0]");
        let below = ground_point(&level, &BBox::new(374.0, 300.0, 20.0, 40.0), Some(RoadUserClass::Pedestrian));
        assert!(below[0].is_finite() && below[1] > 0.0, "in front of the camera: {below:?}");
        let above = ground_point(&level, &BBox::new(374.0, 100.0, 20.0, 40.0), Some(RoadUserClass::Pedestrian));
        assert!(above[0].is_nan() && above[1].is_nan(), "{above:?}");
        let broken = ground_point(&down, &BBox::new(f64::NAN, 0.0, 1.0, 1.0), None);
        assert!(broken[0].is_nan());
    }

    /// One pedestrian box walking right at `speed` px a frame, seen in `frames` (1-based MOT
    /// frames), through the ViBe tracker fed as the tracker stage feeds it: the ids it got.
    fn walk(frames: &[u32], speed: f64, step_gaps: bool) -> Vec<(u32, u32)> {
        walk_ticks(frames, speed, step_gaps, 1.0)
    }

    /// As [`walk`], on a tracker clock of `tick` source frames.
    fn walk_ticks(frames: &[u32], speed: f64, step_gaps: bool, tick: f64) -> Vec<(u32, u32)> {
        use vibe_shared::{BBox, Detection};
        let config = ViBeConfig { frame_rate: 10.0, ..ViBeConfig::default() }.with_max_missed(10);
        let mut t = ViBeTracker::new(config, ImageSpace);
        let mut ids = Vec::new();
        let mut last: Option<u64> = None;
        for &f in frames {
            let frame = u64::from(f - 1);
            if let (Some(l), true) = (last, step_gaps) {
                step_over_gap(&mut t, l, frame, tick, u64::from(config.max_missed()) + 1);
            }
            last = Some(frame);
            let b = BBox::new(100.0 + speed * f64::from(f), 200.0, 40.0, 80.0);
            let d = [Detection { frame: f, bbox: b, score: 0.9, class: Some(RoadUserClass::Pedestrian), ground: None }];
            ids.extend(t.update(f, &d).iter().filter(|r| r.frame == f).map(|r| (f, r.id)));
        }
        ids
    }

    #[test]
    fn the_tracker_steps_over_frames_it_never_saw() {
        // frames 1..=20, then 21..=26 dropped before the tracker, then 27..=40
        let seen: Vec<u32> = (1..=20).chain(27..=40).collect();
        let stepped = walk(&seen, 8.0, true);
        let after: Vec<u32> = stepped.iter().filter(|(f, _)| *f >= 27).map(|&(_, id)| id).collect();
        let before: Vec<u32> = stepped.iter().filter(|(f, _)| *f <= 20).map(|&(_, id)| id).collect();
        assert!(!before.is_empty() && !after.is_empty(), "{stepped:?}");
        assert!(after.iter().chain(&before).all(|&id| id == before[0]), "one identity across the gap: {stepped:?}");
        // fed as if the frames were consecutive, the filter predicts one frame ahead where six
        // passed, and the walker comes back under a new id
        let naive = walk(&seen, 8.0, false);
        let naive_ids: std::collections::BTreeSet<u32> = naive.iter().map(|&(_, id)| id).collect();
        assert!(naive_ids.len() > 1, "the test needs a gap the naive feed cannot bridge: {naive:?}");
        // a gap longer than max_missed (10) deletes the track, as it would in real time
        let long: Vec<u32> = (1..=20).chain(33..=50).collect();
        let ids: std::collections::BTreeSet<u32> = walk(&long, 0.0, true).iter().map(|&(_, id)| id).collect();
        assert_eq!(ids.len(), 2, "{ids:?}");
        // the gap is counted, the steps are capped
        let mut t = ViBeTracker::new(ViBeConfig::default(), ImageSpace);
        assert_eq!(step_over_gap(&mut t, 5, 6, 1.0, 3), 0);
        assert_eq!(step_over_gap(&mut t, 5, 1_000_000, 1.0, 3), 999_994);
    }

    #[test]
    fn paced_frames_are_ticks_and_only_missing_ticks_are_stepped() {
        // 10 fps paced to 5 Hz: a tick is 2 source frames; 30 → 12 Hz: 2.5
        assert_eq!(tracker_clock(10.0, 5.0), (5.0, 2.0));
        assert_eq!(tracker_clock(30.0, 12.0), (12.0, 2.5));
        assert_eq!(tracker_clock(10.0, 0.0), (10.0, 1.0));
        assert_eq!(tracker_clock(10.0, 25.0), (10.0, 1.0), "pacing above the source's rate skips nothing");
        let mut t = ViBeTracker::new(ViBeConfig::default(), ImageSpace);
        // 30 → 12 Hz admits every 2nd or 3rd frame: no tick missed; a paced frame dropped: one
        assert_eq!(step_over_gap(&mut t, 10, 12, 2.5, 31), 0);
        assert_eq!(step_over_gap(&mut t, 12, 15, 2.5, 31), 0);
        assert_eq!(step_over_gap(&mut t, 15, 20, 2.5, 31), 1);
        // every other frame, as pacing to half the rate gives: the walker is confirmed and keeps
        // one identity; stepped a tick per skipped frame too, since a frame nobody saw does not
        // delete a tentative track (`FrameTracker::skip`; an empty update would, every time)
        let paced: Vec<u32> = (1..=60).step_by(2).collect();
        for tick in [2.0, 1.0] {
            let ids: std::collections::BTreeSet<u32> =
                walk_ticks(&paced, 4.0, true, tick).iter().map(|&(_, id)| id).collect();
            assert_eq!(ids.len(), 1, "tick {tick}: {ids:?}");
        }
        // and a paced frame dropped on the way (frames 21..=31 never arrive): one identity
        let dropped: Vec<u32> = paced.iter().copied().filter(|f| !(21..=31).contains(f)).collect();
        let ids: std::collections::BTreeSet<u32> =
            walk_ticks(&dropped, 4.0, true, 2.0).iter().map(|&(_, id)| id).collect();
        assert_eq!(ids.len(), 1, "{ids:?}");
    }

    #[test]
    fn a_file_keeps_its_stream_identity() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.avi"), dir.path().join("b.avi"));
        std::fs::write(&a, b"1234").unwrap();
        std::fs::write(&b, b"1234").unwrap();
        let id = |p: &std::path::Path| stream_id(&SourceSpec::File(p.to_path_buf()));
        assert_eq!(id(&a), id(&a));
        assert_ne!(id(&a), id(&b));
        assert!(Stage::parse("tracker") == Some(Stage::Tracker) && Stage::parse("x").is_none());
    }
}
