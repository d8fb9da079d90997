//! Observability of the edge runtime: Prometheus metrics (text format on `/metrics`), a
//! `/healthz`, and per-stage latency logs for the end-of-run summary.
//!
//! Crates: `prometheus-client` (the Prometheus project's own Rust client: lock-free counters,
//! histograms, and the exact text exposition format) and `tiny_http` (a small blocking HTTP
//! server with no async runtime — one thread serves two paths on a loopback port; hand-rolling
//! HTTP request parsing on a box that runs for months is not worth the risk).

use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use prometheus_client::registry::Registry;

/// The stages, in pipeline order.
pub const STAGES: [&str; 4] = ["source", "detector", "tracker", "exporter"];

type Labels = [(&'static str, &'static str); 1];

fn latency_histogram() -> Histogram {
    // 0.25 ms … ~4 s
    Histogram::new(exponential_buckets(0.000_25, 2.0, 15))
}

/// A stage's state for `/healthz`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum StageState {
    /// Not started yet.
    Starting = 0,
    /// Running.
    Running = 1,
    /// Ended cleanly (end of the source).
    Finished = 2,
    /// Ended with an error.
    Failed = 3,
}

/// Latencies of one stage in microseconds, kept up to a fixed number (allocated once).
pub struct LatencyLog {
    values: Mutex<Vec<u32>>,
}

/// Most latency samples a [`LatencyLog`] keeps (about 18 hours at 15 Hz for the summary; the
/// Prometheus histograms cover any length).
pub const LATENCY_LOG_CAPACITY: usize = 1 << 20;

impl LatencyLog {
    fn new(capacity: usize) -> Self {
        Self { values: Mutex::new(Vec::with_capacity(capacity)) }
    }

    /// Records one latency (dropped silently once the log is full).
    pub fn record(&self, seconds: f64) {
        let mut v = self.values.lock().unwrap_or_else(|p| p.into_inner());
        if v.len() < v.capacity() {
            v.push((seconds * 1e6).clamp(0.0, u32::MAX as f64) as u32);
        }
    }

    /// Latencies recorded (items the stage handled, up to the capacity).
    pub fn count(&self) -> usize {
        self.values.lock().unwrap_or_else(|p| p.into_inner()).len()
    }

    /// (count, p50, p99) in milliseconds.
    pub fn summary(&self) -> (usize, f64, f64) {
        let mut v = self.values.lock().unwrap_or_else(|p| p.into_inner()).clone();
        if v.is_empty() {
            return (0, 0.0, 0.0);
        }
        v.sort_unstable();
        let q = |p: f64| f64::from(v[((v.len() - 1) as f64 * p).round() as usize]) / 1e3;
        (v.len(), q(0.5), q(0.99))
    }
}

/// Every metric of one process, shared by its stages.
pub struct Metrics {
    registry: Registry,
    /// Frames the source published.
    pub frames_in: Counter,
    /// Frames dropped, by reason: `queue_full` (the detector fell behind, drop-oldest), `rate`
    /// (surplus frames of a faster source), `no_consumer` (no detector connected).
    pub frames_dropped: Family<Labels, Counter>,
    /// Completed export files deleted by the disk budget, by reason (`export.max_disk_gb`,
    /// `export.min_free_gb`: budget, low_space_shipped, low_space_unshipped).
    pub export_deleted: Family<Labels, Counter>,
    /// Completed export files the shipper handled (`[ship]`), by result: `shipped` (verified and
    /// marked) or `failed` (every try of a pass failed; tried again at the next pass).
    pub ship_files: Family<Labels, Counter>,
    /// Bytes of the files shipped.
    pub ship_bytes: Counter,
    /// Detection / track batches lost between stages (drop-oldest), by receiving stage.
    pub batches_dropped: Family<Labels, Counter>,
    /// Time a stage spends on one item (receive → publish), by stage.
    pub stage_latency: Family<Labels, Histogram, fn() -> Histogram>,
    /// Time from the source's publish to the end of each stage, by stage.
    pub pipeline_latency: Family<Labels, Histogram, fn() -> Histogram>,
    /// Detector time per frame (preprocess + inference + NMS).
    pub detector_seconds: Histogram,
    /// Appearance embedder time per frame with `[appearance]` (cutting the frame's crops and
    /// one ONNX Runtime batch per class family; part of the detector stage's time, not of
    /// `detector_seconds`).
    pub embedder_seconds: Histogram,
    /// Matches the tracker made, by stage: `appearance` (stage 1, needs embeddings), `iou`,
    /// `nearest`.
    pub tracker_matches: Family<Labels, Counter>,
    /// Tracks the tracker reported in the last frame (confirmed).
    pub tracks_confirmed: Gauge,
    /// Tracks rows written in all.
    pub track_rows: Counter,
    /// Tracker ticks (frames at the tracker's rate: the source's, or `source.rate_hz` when
    /// paced) that never reached it (dropped on the way), over which it advanced its tracks
    /// with no detections, so that predictions and missed counts keep real time.
    pub tracker_gap_frames: Counter,
    /// Rows the exporter acknowledged (durable).
    pub rows_acked: Counter,
    /// Rows written but not yet durable.
    pub rows_pending: Gauge,
    /// Seconds between the newest batch the exporter wrote and the newest it made durable.
    pub exporter_lag: Gauge<f64, AtomicU64>,
    /// Stage restarts by the supervisor.
    pub restarts: Family<Labels, Counter>,
    states: [AtomicU8; 4],
    /// Time base of `busy_ns` and `pending_ns`.
    started: Instant,
    /// Per stage: 1 + ns since `started` at which it took its current item; 0 when idle.
    busy_ns: [AtomicU64; 4],
    /// Per stage: 1 + ns since `started` of the first item its predecessor (in this process)
    /// handed on after the stage last took one; 0 when none.
    pending_ns: [AtomicU64; 4],
    /// `/healthz` stall threshold in ms (0: off).
    stall_ms: AtomicU64,
    /// Per-stage latency logs for the summary (index as [`STAGES`]).
    pub latency_log: [LatencyLog; 4],
    /// End-to-end latency (source publish → exporter write) for the summary.
    pub e2e_log: LatencyLog,
    /// Embedder time per frame for the summary.
    pub embedder_log: LatencyLog,
}

/// The tracker's match stages, as `ViBeTracker::stage_counts` orders them (label values of
/// [`Metrics::tracker_matches`]).
pub const MATCH_STAGES: [&str; 3] = ["appearance", "iou", "nearest"];

impl Metrics {
    /// A fresh set, registered under the `vibe_` prefix.
    pub fn new() -> Arc<Self> {
        Self::with_log_capacity(LATENCY_LOG_CAPACITY)
    }

    /// As [`new`](Self::new), with latency logs of `capacity` samples.
    pub fn with_log_capacity(capacity: usize) -> Arc<Self> {
        let mut registry = Registry::with_prefix("vibe");
        let m = Self {
            frames_in: Counter::default(),
            frames_dropped: Family::default(),
            export_deleted: Family::default(),
            ship_files: Family::default(),
            ship_bytes: Counter::default(),
            batches_dropped: Family::default(),
            stage_latency: Family::new_with_constructor(latency_histogram as fn() -> Histogram),
            pipeline_latency: Family::new_with_constructor(latency_histogram as fn() -> Histogram),
            detector_seconds: latency_histogram(),
            embedder_seconds: latency_histogram(),
            tracker_matches: Family::default(),
            tracks_confirmed: Gauge::default(),
            track_rows: Counter::default(),
            tracker_gap_frames: Counter::default(),
            rows_acked: Counter::default(),
            rows_pending: Gauge::default(),
            exporter_lag: Gauge::default(),
            restarts: Family::default(),
            states: Default::default(),
            started: Instant::now(),
            busy_ns: Default::default(),
            pending_ns: Default::default(),
            stall_ms: AtomicU64::new(0),
            latency_log: std::array::from_fn(|_| LatencyLog::new(capacity)),
            e2e_log: LatencyLog::new(capacity),
            embedder_log: LatencyLog::new(capacity),
            registry: Registry::default(),
        };
        registry.register("frames_in", "Frames the source published", m.frames_in.clone());
        registry.register("frames_dropped", "Frames dropped, by reason", m.frames_dropped.clone());
        registry.register(
            "export_deleted",
            "Export files deleted by the disk budget, by reason",
            m.export_deleted.clone(),
        );
        registry.register("ship_files", "Completed export files shipped or failed, by result", m.ship_files.clone());
        registry.register("ship_bytes", "Bytes of the export files shipped", m.ship_bytes.clone());
        registry.register("batches_dropped", "Batches lost between stages, by stage", m.batches_dropped.clone());
        registry.register("stage_latency_seconds", "Time a stage spends on one item", m.stage_latency.clone());
        registry.register(
            "pipeline_latency_seconds",
            "Time from the source's publish to the end of a stage",
            m.pipeline_latency.clone(),
        );
        registry.register("detector_seconds", "Detector time per frame", m.detector_seconds.clone());
        registry.register(
            "embedder_seconds",
            "Appearance embedder time per frame (crops + one batch per family)",
            m.embedder_seconds.clone(),
        );
        registry.register("tracker_matches", "Matches the tracker made, by stage", m.tracker_matches.clone());
        registry.register("tracks_confirmed", "Confirmed tracks in the last frame", m.tracks_confirmed.clone());
        registry.register("track_rows", "Track rows the tracker reported", m.track_rows.clone());
        registry.register(
            "tracker_gap_frames",
            "Frames the tracker stepped over without detections (never reached it)",
            m.tracker_gap_frames.clone(),
        );
        registry.register("rows_acked", "Rows the exporter made durable", m.rows_acked.clone());
        registry.register("rows_pending", "Rows written but not yet durable", m.rows_pending.clone());
        registry.register("exporter_lag_seconds", "Newest written minus newest durable batch", m.exporter_lag.clone());
        registry.register("stage_restarts", "Stage restarts by the supervisor", m.restarts.clone());
        Arc::new(Self { registry, ..m })
    }

    /// The Prometheus text exposition of every metric.
    pub fn encode(&self) -> String {
        let mut out = String::new();
        let _ = encode(&mut out, &self.registry);
        out
    }

    /// Sets a stage's state for `/healthz`.
    pub fn set_state(&self, stage: usize, state: StageState) {
        if let Some(s) = self.states.get(stage) {
            s.store(state as u8, Ordering::Relaxed);
        }
    }

    fn now_ns(&self) -> u64 {
        self.started.elapsed().as_nanos() as u64
    }

    /// `/healthz` reports a running stage as stalled (503) when it has handled nothing for
    /// longer than `after` while its input is live (zero: never).
    pub fn set_stall_timeout(&self, after: Duration) {
        self.stall_ms.store(after.as_millis() as u64, Ordering::Relaxed);
    }

    /// A stage took an item (a frame, a batch) and is working on it.
    pub fn begin(&self, stage: usize) {
        if let (Some(b), Some(p)) = (self.busy_ns.get(stage), self.pending_ns.get(stage)) {
            b.store(self.now_ns() + 1, Ordering::Relaxed);
            p.store(0, Ordering::Relaxed);
        }
    }

    /// A stage finished with an item without handing anything on (skipped it).
    pub fn idle(&self, stage: usize) {
        if let Some(b) = self.busy_ns.get(stage) {
            b.store(0, Ordering::Relaxed);
        }
    }

    /// A stage finished an item and handed it on to the next.
    pub fn handed_on(&self, stage: usize) {
        self.idle(stage);
        if let Some(next) = self.pending_ns.get(stage + 1) {
            let _ = next.compare_exchange(0, self.now_ns() + 1, Ordering::Relaxed, Ordering::Relaxed);
        }
    }

    /// How long a running stage has made no progress while its input is live, if that is past
    /// the stall threshold. Its input is live when it is working on an item (it took one and has
    /// not finished it: a hung inference, a stuck write, a source read that does not return) or,
    /// for a stage whose predecessor runs in this process (threads mode), when the predecessor
    /// handed on an item that the stage has not taken. In process mode each stage process sees
    /// only the first kind.
    pub fn stalled(&self, stage: usize) -> Option<Duration> {
        let limit = self.stall_ms.load(Ordering::Relaxed);
        if limit == 0 || self.states.get(stage)?.load(Ordering::Relaxed) != StageState::Running as u8 {
            return None;
        }
        let now = self.now_ns() + 1;
        let since = |t: &AtomicU64| match t.load(Ordering::Relaxed) {
            0 => Duration::ZERO,
            t => Duration::from_nanos(now.saturating_sub(t)),
        };
        let idle = since(&self.busy_ns[stage]).max(since(&self.pending_ns[stage]));
        (idle > Duration::from_millis(limit)).then_some(idle)
    }

    /// Whether every stage is running (started, not finished or failed).
    pub fn all_running(&self) -> bool {
        self.states.iter().all(|s| s.load(Ordering::Relaxed) == StageState::Running as u8)
    }

    /// Whether no stage failed or stalled, and one line per stage.
    pub fn health(&self) -> (bool, String) {
        let mut ok = true;
        let mut text = String::new();
        for (i, (name, s)) in STAGES.iter().zip(&self.states).enumerate() {
            let state = match s.load(Ordering::Relaxed) {
                0 => "starting".to_string(),
                1 => match self.stalled(i) {
                    Some(idle) => {
                        ok = false;
                        format!("stalled: no item handled for {:.1} s while its input is live", idle.as_secs_f64())
                    }
                    None => "running".to_string(),
                },
                2 => "finished".to_string(),
                _ => {
                    ok = false;
                    "failed".to_string()
                }
            };
            text.push_str(&format!("{name} {state}\n"));
        }
        (ok, text)
    }

    /// The counter of one label value (look it up once, outside the hot loop).
    pub fn counter(family: &Family<Labels, Counter>, key: &'static str, value: &'static str) -> Counter {
        family.get_or_create(&[(key, value)]).clone()
    }

    /// The histogram of one stage (look it up once, outside the hot loop).
    pub fn histogram(family: &Family<Labels, Histogram, fn() -> Histogram>, stage: &'static str) -> Histogram {
        family.get_or_create(&[("stage", stage)]).clone()
    }

    /// One summary line per stage: items, p50, p99 (ms) of the stage time and of the time since
    /// the source published.
    pub fn summary(&self) -> String {
        let mut out = String::new();
        for (i, name) in STAGES.iter().enumerate() {
            let (n, p50, p99) = self.latency_log[i].summary();
            if n > 0 {
                out.push_str(&format!("{name}: {n} items, stage time p50 {p50:.2} ms, p99 {p99:.2} ms\n"));
            }
        }
        let (n, p50, p99) = self.embedder_log.summary();
        if n > 0 {
            out.push_str(&format!("embedder (in the detector's time): {n} frames, p50 {p50:.2} ms, p99 {p99:.2} ms\n"));
        }
        if self.latency_log[2].summary().0 > 0 {
            let [a, i, nn] = MATCH_STAGES.map(|s| Self::counter(&self.tracker_matches, "stage", s).get());
            out.push_str(&format!("tracker matches by stage: appearance {a}, IOU {i}, nearest {nn}\n"));
        }
        let mut drops = Vec::new();
        for reason in ["queue_full", "rate", "no_consumer"] {
            let n = Self::counter(&self.frames_dropped, "reason", reason).get();
            if n > 0 {
                drops.push(format!("frames {reason} {n}"));
            }
        }
        for stage in ["tracker", "exporter"] {
            let n = Self::counter(&self.batches_dropped, "stage", stage).get();
            if n > 0 {
                drops.push(format!("batches lost before the {stage} {n}"));
            }
        }
        if !drops.is_empty() {
            out.push_str(&format!("dropped: {}\n", drops.join(", ")));
        }
        let (n, p50, p99) = self.e2e_log.summary();
        if n > 0 {
            out.push_str(&format!("end to end (source publish → rows written): p50 {p50:.2} ms, p99 {p99:.2} ms\n"));
        }
        out
    }
}

/// The HTTP endpoint: `/metrics` and `/healthz` on `127.0.0.1:port`, on its own thread; it
/// stops when dropped.
pub struct Endpoint {
    server: Arc<tiny_http::Server>,
    thread: Option<JoinHandle<()>>,
    /// The port it listens on (useful with port 0 in tests).
    pub port: u16,
}

impl Endpoint {
    /// Serves `metrics` on the loopback port (0: any free port).
    pub fn start(port: u16, metrics: Arc<Metrics>) -> anyhow::Result<Self> {
        let server = tiny_http::Server::http(("127.0.0.1", port))
            .map_err(|e| anyhow::anyhow!("metrics endpoint 127.0.0.1:{port}: cannot listen: {e} (metrics.port)"))?;
        let port = server.server_addr().to_ip().map_or(port, |a| a.port());
        let server = Arc::new(server);
        let theirs = Arc::clone(&server);
        let thread = std::thread::Builder::new()
            .name("metrics".into())
            .spawn(move || {
                for request in theirs.incoming_requests() {
                    let (code, body, kind) = match request.url() {
                        "/metrics" => {
                            (200, metrics.encode(), "application/openmetrics-text; version=1.0.0; charset=utf-8")
                        }
                        "/healthz" => {
                            let (ok, text) = metrics.health();
                            (if ok { 200 } else { 503 }, text, "text/plain; charset=utf-8")
                        }
                        _ => (404, "not found: try /metrics or /healthz\n".into(), "text/plain; charset=utf-8"),
                    };
                    let mut response = tiny_http::Response::from_string(body).with_status_code(code);
                    if let Ok(h) = tiny_http::Header::from_bytes(&b"Content-Type"[..], kind.as_bytes()) {
                        response.add_header(h);
                    }
                    let _ = request.respond(response);
                }
            })
            .map_err(|e| anyhow::anyhow!("metrics thread: {e}"))?;
        Ok(Self { server, thread: Some(thread), port })
    }
}

impl Drop for Endpoint {
    fn drop(&mut self) {
        self.server.unblock();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    fn get(port: u16, path: &str) -> String {
        let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
        write!(s, "GET {path} HTTP/1.0\r\nHost: x\r\n\r\n").unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap();
        out
    }

    #[test]
    fn endpoint_serves_metrics_and_health() {
        let m = Metrics::with_log_capacity(16);
        m.frames_in.inc_by(3);
        Metrics::counter(&m.frames_dropped, "reason", "queue_full").inc();
        Metrics::histogram(&m.stage_latency, "detector").observe(0.01);
        let e = Endpoint::start(0, Arc::clone(&m)).unwrap();
        let body = get(e.port, "/metrics");
        assert!(body.contains("vibe_frames_in_total 3"), "{body}");
        assert!(body.contains("vibe_frames_dropped_total{reason=\"queue_full\"} 1"), "{body}");
        assert!(body.contains("vibe_stage_latency_seconds_count{stage=\"detector\"} 1"), "{body}");
        assert!(get(e.port, "/healthz").starts_with("HTTP/1.0 200") || get(e.port, "/healthz").contains(" 200 "));
        m.set_state(1, StageState::Failed);
        let h = get(e.port, "/healthz");
        assert!(h.contains(" 503 ") && h.contains("detector failed"), "{h}");
        assert!(get(e.port, "/nope").contains(" 404 "));
    }

    #[test]
    fn healthz_names_a_stalled_stage() {
        let m = Metrics::with_log_capacity(16);
        m.set_stall_timeout(Duration::from_millis(100));
        for stage in 0..4 {
            m.set_state(stage, StageState::Running);
        }
        let e = Endpoint::start(0, Arc::clone(&m)).unwrap();
        // the detector takes a frame and never finishes it
        m.begin(1);
        // the tracker is idle with nothing waiting (the detector handed nothing on): not stalled
        std::thread::sleep(Duration::from_millis(150));
        let h = get(e.port, "/healthz");
        assert!(h.contains(" 503 ") && h.contains("detector stalled"), "{h}");
        assert!(h.contains("source running") && h.contains("tracker running"), "{h}");
        // it finishes and hands the frame on: healthy again, but the tracker never takes it
        m.handed_on(1);
        assert!(m.health().0, "{}", m.health().1);
        std::thread::sleep(Duration::from_millis(150));
        let (ok, text) = m.health();
        assert!(!ok && text.contains("tracker stalled") && text.contains("detector running"), "{text}");
        // the tracker takes it: fine; a finished stage never stalls
        m.begin(2);
        m.handed_on(2);
        m.begin(3);
        m.set_state(3, StageState::Finished);
        std::thread::sleep(Duration::from_millis(150));
        assert!(m.health().0, "{}", m.health().1);
        // the threshold 0 turns the check off
        m.begin(1);
        m.set_stall_timeout(Duration::ZERO);
        std::thread::sleep(Duration::from_millis(20));
        assert!(m.health().0);
    }

    #[test]
    fn the_summary_reports_the_embedder_and_the_trackers_matches() {
        let m = Metrics::with_log_capacity(16);
        assert!(!m.summary().contains("embedder") && !m.summary().contains("tracker matches"), "nothing ran");
        m.latency_log[2].record(0.001);
        for (stage, n) in MATCH_STAGES.iter().zip([7, 2, 1]) {
            Metrics::counter(&m.tracker_matches, "stage", stage).inc_by(n);
        }
        m.embedder_log.record(0.004);
        m.embedder_seconds.observe(0.004);
        let s = m.summary();
        assert!(s.contains("tracker matches by stage: appearance 7, IOU 2, nearest 1"), "{s}");
        assert!(s.contains("embedder (in the detector's time): 1 frames, p50 4.00 ms"), "{s}");
        let text = m.encode();
        assert!(text.contains("vibe_tracker_matches_total{stage=\"appearance\"} 7"), "{text}");
        assert!(text.contains("vibe_embedder_seconds_count 1"), "{text}");
    }

    #[test]
    fn latency_summary_quantiles() {
        let log = LatencyLog::new(1000);
        for i in 1..=100 {
            log.record(f64::from(i) * 1e-3);
        }
        let (n, p50, p99) = log.summary();
        assert_eq!(n, 100);
        assert!((p50 - 50.0).abs() <= 1.0 && (p99 - 99.0).abs() <= 1.0, "{p50} {p99}");
    }
}
