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

use super::messages::{
    DetectionBatch, DetectionMsg, FrameHeader, TrackBatch, TrackMsg, FLAG_END, FLAG_LIVE, MAX_TRACKS,
};
use crate::config::Loaded;
use crate::metrics::{Metrics, StageState, STAGES};
use crate::source::pace::RatePacer;
use crate::source::{SourceError, SourceSpec, VideoSource};
use crate::track::{FrameTracker, ImageSpace, Projector, ViBeConfig, ViBeTracker};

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

fn ice<E: std::fmt::Debug>(what: String) -> impl FnOnce(E) -> anyhow::Error {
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
    publisher.send_copy(end).map_err(ice("send the end marker".into()))?;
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
            let e = &cfg.config.export;
            let options = crate::export::ExportOptions {
                trajectories: e.trajectories,
                mot: e.mot,
                fsync_interval: Duration::from_millis(e.fsync_interval_ms),
            };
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
        .map_err(ice("frames publisher".into()))?;
    let progress_service = batch_service::<u64>(&node, cfg, "progress")?;
    let progress = progress_service.subscriber_builder().create().map_err(ice("progress subscriber".into()))?;
    let exported_service = batch_service::<u64>(&node, cfg, "exported")?;
    let exported = exported_service.subscriber_builder().create().map_err(ice("exported subscriber".into()))?;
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
        let mut sample = publisher.loan_slice_uninit(bytes).map_err(ice("loan a frame".into()))?;
        let ptr = sample.payload_mut().as_mut_ptr() as *mut c_void;
        // SAFETY: the sample holds `bytes` = h × w × 3 bytes and outlives `shm`.
        let mut shm = unsafe { mat_over(h, w, ptr)? };
        let direct = (sw, sh) == (w, h);
        let read = if direct { video.read_into(&mut shm) } else { video.read_into(&mut private) };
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
                tracing::warn!("{e}");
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
        };
        drop(shm);
        // SAFETY: every byte was written by the decoder or the resize above.
        let sample = unsafe { sample.assume_init() };
        let receivers = sample.send().map_err(ice("send a frame".into()))?;
        if receivers == 0 {
            no_consumer.inc();
        }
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
    let mut sample = publisher.loan_slice_uninit(0).map_err(ice("loan the end marker".into()))?;
    *sample.user_header_mut() =
        FrameHeader { stream, flags: flags | FLAG_END, seq, sent_ns: wall_ns(), ..Default::default() };
    // SAFETY: an empty slice has nothing to initialise.
    unsafe { sample.assume_init() }.send().map_err(ice("send the end marker".into()))?;
    ctx.progress.finish_and_clear();
    tracing::info!(frames = sent, "source finished");
    linger(ctx, &node, || frames.dynamic_config().number_of_subscribers());
    Ok(())
}

fn detector(ctx: &StageContext) -> anyhow::Result<()> {
    let cfg = &ctx.config;
    let mut det = crate::detect::Detector::new(&cfg.detector())?;
    let node = node("detector")?;
    let frames = frames_service(&node, cfg)?;
    let dets = batch_service::<DetectionBatch>(&node, cfg, "detections")?;
    let progress_service = batch_service::<u64>(&node, cfg, "progress")?;
    let progress = progress_service.publisher_builder().create().map_err(ice("progress publisher".into()))?;
    let publisher = dets.publisher_builder().create().map_err(ice("detections publisher".into()))?;
    if !wait_until(ctx, &node, "the tracker to connect", || dets.dynamic_config().number_of_subscribers() > 0) {
        return Ok(());
    }
    let subscriber: Subscriber<Svc, [u8], FrameHeader> = frames
        .subscriber_builder()
        .buffer_size(cfg.config.pipeline.frame_buffer)
        .create()
        .map_err(ice("frames subscriber".into()))?;
    let m = &ctx.metrics;
    let dropped = Metrics::counter(&m.frames_dropped, "reason", "queue_full");
    let stage_time = Metrics::histogram(&m.stage_latency, "detector");
    let since_source = Metrics::histogram(&m.pipeline_latency, "detector");
    let mut gaps = Gaps::default();
    let mut times = crate::detect::StageTimes::default();
    let mut seq: u32 = 0;
    let mut last = FrameHeader::default();
    loop {
        let Some(sample) = subscriber.receive().map_err(ice("receive a frame".into()))? else {
            if upstream_finished() {
                break;
            }
            if ctx.stopped() || node.wait(IDLE).is_err() {
                ctx.stop.store(true, Ordering::Relaxed);
                return Ok(());
            }
            continue;
        };
        let t0 = Instant::now();
        let header = *sample.user_header();
        let origin = sample.header().publisher_id().value();
        dropped.inc_by(gaps.lost(origin, header.seq));
        last = header;
        if header.flags & FLAG_END != 0 {
            break;
        }
        let payload = sample.payload();
        if payload.len() < header.pixel_bytes() || header.width == 0 {
            tracing::warn!(frame = header.frame, "frame sample smaller than its header says; skipped");
            continue;
        }
        // SAFETY: the payload holds height × width × 3 bytes and lives until `sample` drops;
        // OpenCV only reads through this header (the preprocessor resizes from it).
        let mat = unsafe { mat_over(header.height as i32, header.width as i32, payload.as_ptr() as *mut c_void)? };
        let before = times;
        let boxes = det.detect_timed(&mat, &mut times)?;
        let spent = (times.preprocess + times.inference + times.postprocess)
            - (before.preprocess + before.inference + before.postprocess);
        m.detector_seconds.observe(spent.as_secs_f64());
        let mut out = publisher
            .loan_uninit()
            .map_err(ice("loan a detection batch".into()))?
            .write_payload(DetectionBatch::default());
        let batch = out.payload_mut();
        batch.clear(header.frame, header.timestamp_ns);
        batch.flags = header.flags;
        batch.seq = seq;
        batch.stream = header.stream;
        batch.sent_ns = header.sent_ns;
        for b in boxes {
            batch.push(DetectionMsg::new(b.bbox, b.score, Some(b.class)));
        }
        drop(mat);
        drop(sample);
        out.send().map_err(ice("send detections".into()))?;
        let _ = progress.send_copy(header.frame);
        seq = seq.wrapping_add(1);
        let dt = t0.elapsed().as_secs_f64();
        stage_time.observe(dt);
        m.latency_log[1].record(dt);
        since_source.observe(wall_ns().saturating_sub(header.sent_ns) as f64 * 1e-9);
    }
    drop(subscriber);
    let mut out =
        publisher.loan_uninit().map_err(ice("loan the end marker".into()))?.write_payload(DetectionBatch::default());
    let end = out.payload_mut();
    end.flags = last.flags | FLAG_END;
    end.stream = last.stream;
    end.seq = seq;
    end.frame = last.frame;
    out.send().map_err(ice("send the end marker".into()))?;
    linger(ctx, &node, || dets.dynamic_config().number_of_subscribers());
    Ok(())
}

/// Frame rate of the tracker's velocities: the configured processing rate, else the file's
/// declared rate, else 15 Hz.
fn tracker_rate(cfg: &Loaded) -> f64 {
    let sc = &cfg.config.source;
    if sc.rate_hz > 0.0 {
        return sc.rate_hz;
    }
    match cfg.source_spec() {
        spec @ SourceSpec::File(_) => VideoSource::open_spec(&spec).map(|v| v.fps()).ok().filter(|&f| f > 0.0),
        _ => None,
    }
    .unwrap_or(crate::source::pace::DEFAULT_RATE_HZ)
}

fn tracker(ctx: &StageContext) -> anyhow::Result<()> {
    let cfg = &ctx.config;
    let t = &cfg.config.tracker;
    let vibe = ViBeConfig {
        confirm_after: t.confirm_after,
        max_missed: t.max_missed,
        backfill: t.backfill,
        frame_rate: tracker_rate(cfg),
        ..ViBeConfig::default()
    };
    match cfg.camera_path() {
        Some(path) => {
            let file = vibe_shared::formats::camera::read_camera(&path)?;
            let camera = vibe_calib::Camera::from_file(&file);
            track_loop(ctx, || ViBeTracker::new(vibe, crate::track::run::camera_ground(&camera)))
        }
        None => track_loop(ctx, || ViBeTracker::new(vibe, ImageSpace)),
    }
}

fn track_loop<P: Projector>(ctx: &StageContext, make: impl Fn() -> ViBeTracker<P>) -> anyhow::Result<()> {
    let cfg = &ctx.config;
    let node = node("tracker")?;
    let dets = batch_service::<DetectionBatch>(&node, cfg, "detections")?;
    let tracks = batch_service::<TrackBatch>(&node, cfg, "tracks")?;
    let publisher = tracks.publisher_builder().create().map_err(ice("tracks publisher".into()))?;
    if !wait_until(ctx, &node, "the exporter to connect", || tracks.dynamic_config().number_of_subscribers() > 0) {
        return Ok(());
    }
    let subscriber = dets
        .subscriber_builder()
        .buffer_size(cfg.config.pipeline.batch_buffer)
        .create()
        .map_err(ice("detections subscriber".into()))?;
    let m = &ctx.metrics;
    let dropped = Metrics::counter(&m.batches_dropped, "stage", "tracker");
    let stage_time = Metrics::histogram(&m.stage_latency, "tracker");
    let since_source = Metrics::histogram(&m.pipeline_latency, "tracker");
    let mut tracker = make();
    let mut gaps = Gaps::default();
    let mut detections: Vec<vibe_shared::Detection> = Vec::with_capacity(super::messages::MAX_DETECTIONS);
    // capture times of recent frames, for the rows a track had before its confirmation
    let mut times = [(u64::MAX, 0u64); 128];
    let mut stream = 0u64;
    let mut last_frame: Option<u64> = None;
    let mut seq: u32 = 0;
    let mut end = TrackBatch::default();
    loop {
        let Some(sample) = subscriber.receive().map_err(ice("receive detections".into()))? else {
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
        let t0 = Instant::now();
        let batch: &DetectionBatch = sample.payload();
        let sent_ns = batch.sent_ns;
        dropped.inc_by(gaps.lost(sample.header().publisher_id().value(), batch.seq));
        if batch.flags & FLAG_END != 0 {
            end.flags = batch.flags;
            end.stream = batch.stream;
            end.frame = batch.frame;
            break;
        }
        if batch.stream != stream {
            if stream != 0 {
                tracker = make();
            }
            stream = batch.stream;
            last_frame = None;
        }
        if last_frame.is_some_and(|l| batch.frame <= l) {
            // a restarted source re-sends frames this tracker has seen
            continue;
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
        let rows = tracker.update(mot_frame, &detections);
        let mut out =
            publisher.loan_uninit().map_err(ice("loan a track batch".into()))?.write_payload(TrackBatch::default());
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
                class: r.class.map_or(super::messages::NO_CLASS, |c| c.code()),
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
        drop(sample);
        out.send().map_err(ice("send tracks".into()))?;
        seq = seq.wrapping_add(1);
        let dt = t0.elapsed().as_secs_f64();
        stage_time.observe(dt);
        m.latency_log[2].record(dt);
        since_source.observe(wall_ns().saturating_sub(sent_ns) as f64 * 1e-9);
    }
    drop(subscriber);
    end.flags |= FLAG_END;
    end.seq = seq;
    publisher.send_copy(end).map_err(ice("send the end marker".into()))?;
    linger(ctx, &node, || tracks.dynamic_config().number_of_subscribers());
    Ok(())
}

fn exporter(ctx: &StageContext) -> anyhow::Result<()> {
    let cfg = &ctx.config;
    let e = &cfg.config.export;
    let options = crate::export::ExportOptions {
        trajectories: e.trajectories,
        mot: e.mot,
        fsync_interval: Duration::from_millis(e.fsync_interval_ms),
    };
    let dir = cfg.export_dir();
    let mut exporter = crate::export::Exporter::open(&dir, options)?;
    if let Some(c) = exporter.committed() {
        tracing::info!(dir = %dir.display(), frame = c.frame, rows = c.rows, "exporter recovered its journal");
    }
    let node = node("exporter")?;
    let tracks = batch_service::<TrackBatch>(&node, cfg, "tracks")?;
    let exported_service = batch_service::<u64>(&node, cfg, "exported")?;
    let exported = exported_service.publisher_builder().create().map_err(ice("exported publisher".into()))?;
    let subscriber = tracks
        .subscriber_builder()
        .buffer_size(cfg.config.pipeline.batch_buffer)
        .create()
        .map_err(ice("tracks subscriber".into()))?;
    let m = &ctx.metrics;
    let dropped = Metrics::counter(&m.batches_dropped, "stage", "exporter");
    let stage_time = Metrics::histogram(&m.stage_latency, "exporter");
    let since_source = Metrics::histogram(&m.pipeline_latency, "exporter");
    let mut gaps = Gaps::default();
    let mut acked = 0u64;
    loop {
        let Some(sample) = subscriber.receive().map_err(ice("receive tracks".into()))? else {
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
        let t0 = Instant::now();
        let origin = sample.header().publisher_id().value();
        let batch: &TrackBatch = sample.payload();
        dropped.inc_by(gaps.lost(origin, batch.seq));
        exporter.push(batch, origin)?;
        let _ = exported.send_copy(batch.frame);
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
            return Ok(());
        }
        let dt = t0.elapsed().as_secs_f64();
        stage_time.observe(dt);
        m.latency_log[3].record(dt);
        let e2e = wall_ns().saturating_sub(batch.sent_ns) as f64 * 1e-9;
        since_source.observe(e2e);
        m.e2e_log.record(e2e);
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
