//! The crash-safe exporter: confirmed tracks → hourly trajectory CSV (INTERACTION columns,
//! ground-plane metres) and, optionally, hourly MOTChallenge text of the image-space boxes and
//! of the detections the tracker was fed (`tracks-*.txt`, `detections-*.txt`).
//!
//! # Durability protocol
//!
//! - The rows of the current hour are appended to `<name>.partial` (the CSV header first).
//! - At most every `fsync_interval` (or after every batch when it is zero) the data files are
//!   flushed and fsynced, then one **commit record** is appended to `exporter.journal` and
//!   fsynced. Only then are the rows counted as acknowledged ([`Exporter::acked_rows`]). A
//!   record holds the data files' committed lengths, the last batch's stream and frame (the
//!   watermark), and the track-id bookkeeping; it ends with a checksum.
//! - When a batch of a later hour arrives (or the stream ends), the hour is committed, its
//!   files fsynced and renamed to their final names, and the folder fsynced; the journal is then
//!   rewritten (atomically) to its last record so it stays small.
//! - At start-up [`Exporter::open`] recovers: the last record with a good checksum wins, a torn
//!   tail of the journal is cut off, the open hour's partial files are truncated to their
//!   committed lengths (which drops a torn last line and every uncommitted row), and partial
//!   files no record names are removed. Batches of the same stream up to the watermark are
//!   skipped, so re-delivered rows are not written twice.
//!
//! Track ids: a tracker that starts again (a new process, a new stream) numbers its tracks from
//! 1 again; the exporter detects the new publisher (or stream) and offsets its ids past every id
//! written so far, so an id in the output always means one object. The publisher identity is in
//! the journal, so an exporter that restarts under a tracker that kept running keeps the offset.

use std::fmt::Write as _;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use vibe_shared::formats::trajectory::{SigmaField, COLUMNS, UNCERTAINTY_COLUMNS};
use vibe_shared::motion::HeadingHold;
use vibe_shared::RoadUserClass;

use crate::wire::{DetectionBatch, DetectionMsg, TrackBatch, TrackMsg, FLAG_LIVE};

pub mod budget;
mod journal;
mod lock;
use journal::last_record;
pub use journal::{fnv1a32, fnv1a64, read_watermark, Commit, JOURNAL};
pub use lock::ExportLock;

/// Suffix of a file that is still being written.
pub const PARTIAL: &str = ".partial";
const HOUR_NS: u64 = 3_600_000_000_000;
/// What the exporter writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExportOptions {
    /// Trajectory CSV (rows without a ground point are left out, and counted).
    pub trajectories: bool,
    /// MOTChallenge text of the image-space boxes.
    pub mot: bool,
    /// MOTChallenge detection text (id -1, the score, the class code in column 8) of every
    /// detection the tracker was fed, for scoring a tracker offline on the very same input.
    pub mot_detections: bool,
    /// Longest time between two commits (zero: commit after every batch).
    pub fsync_interval: Duration,
    /// The folder's disk budget (off by default): applied when an hour completes, at start-up
    /// and every [`BUDGET_EVERY`].
    pub budget: budget::Budget,
}

/// How often the disk budget is checked between hour boundaries.
pub const BUDGET_EVERY: Duration = Duration::from_secs(10);

impl ExportOptions {
    /// The options of a configuration's `[export]` section.
    pub fn from_section(e: &crate::config::ExportSection) -> Self {
        Self {
            trajectories: e.trajectories,
            mot: e.mot,
            mot_detections: e.mot_detections,
            fsync_interval: Duration::from_millis(e.fsync_interval_ms),
            budget: budget::Budget::from_gb(e.max_disk_gb, e.min_free_gb),
        }
    }
}

/// Slots of the exporter's heading table (a fixed table: no allocation per row, bounded over
/// months of ids).
const HEADING_SLOTS: usize = 1024;

/// The held heading of every live track, in a fixed table indexed by id modulo its size. Ids
/// are handed out in sequence, so two tracks share a slot only when one lives while 1024 newer
/// ones are born; then the older one's held heading is lost (it takes its current velocity's,
/// or 0, again).
struct Headings {
    slots: Vec<(u32, HeadingHold)>,
}

impl Headings {
    fn new() -> Self {
        Self { slots: vec![(0, HeadingHold::new(None)); HEADING_SLOTS] }
    }

    fn update(&mut self, id: u32, vx: f64, vy: f64) -> f64 {
        let slot = &mut self.slots[id as usize % HEADING_SLOTS];
        if slot.0 != id {
            *slot = (id, HeadingHold::new(None));
        }
        slot.1.update(vx, vy)
    }
}

/// Civil date (y, m, d) of a day count since 1970-01-01 (Howard Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

/// The final file name of an hour: `trajectories-20261212T10.csv` (UTC) for a live stream,
/// `trajectories-<stream>-h0003.csv` (hours from the start of the file) for a file.
pub fn hour_file(prefix: &str, ext: &str, live: bool, stream: u64, hour: u64) -> String {
    if live {
        let (y, m, d) = civil_from_days((hour / 24) as i64);
        format!("{prefix}-{y:04}{m:02}{d:02}T{:02}.{ext}", hour % 24)
    } else {
        format!("{prefix}-{stream:016x}-h{hour:04}.{ext}")
    }
}

struct Output {
    path: PathBuf,
    writer: BufWriter<File>,
    len: u64,
    rows: u64,
    /// A trajectory file whose header has the [`UNCERTAINTY_COLUMNS`] (every file this version
    /// starts; an hour resumed from an older version's partial file keeps its own columns).
    uncertainty: bool,
}

/// The trajectory CSV header this version writes.
fn csv_header() -> String {
    format!("{},{}\n", COLUMNS.join(","), UNCERTAINTY_COLUMNS.join(","))
}

impl Output {
    fn create(path: PathBuf, header: &str) -> std::io::Result<Self> {
        let mut writer = BufWriter::with_capacity(64 * 1024, File::create(&path)?);
        writer.write_all(header.as_bytes())?;
        let uncertainty = header == csv_header();
        Ok(Self { path, writer, len: header.len() as u64, rows: 0, uncertainty })
    }

    fn reopen(path: PathBuf, len: u64) -> std::io::Result<Self> {
        let file = OpenOptions::new().read(true).write(true).open(&path)?;
        file.set_len(len)?;
        file.sync_all()?;
        let mut file = file;
        let mut head = vec![0u8; csv_header().len()];
        let uncertainty = file.read_exact(&mut head).is_ok() && head == csv_header().as_bytes();
        file.seek(SeekFrom::End(0))?;
        Ok(Self { path, writer: BufWriter::with_capacity(64 * 1024, file), len, rows: 1, uncertainty })
    }

    fn sync(&mut self) -> std::io::Result<()> {
        self.writer.flush()?;
        self.writer.get_ref().sync_data()
    }

    fn final_path(&self) -> PathBuf {
        let s = self.path.to_string_lossy();
        PathBuf::from(s.strip_suffix(PARTIAL).unwrap_or(&s).to_string())
    }
}

struct Hour {
    hour: u64,
    csv: Option<Output>,
    mot: Option<Output>,
    det: Option<Output>,
}

/// What the exporter needs of a frame besides its rows: where it comes from and when.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameMeta {
    /// Identity of the source stream.
    pub stream: u64,
    /// The frame (0-based source index).
    pub frame: u64,
    /// Capture time, ns (wall clock for a live source, from the file's start otherwise).
    pub timestamp_ns: u64,
    /// Wall-clock time the source published the frame, ns since the Unix epoch (for the lag).
    pub sent_ns: u64,
    /// The source is live.
    pub live: bool,
    /// The stream ended here: complete its files.
    pub end: bool,
}

impl FrameMeta {
    /// The meta of a tracker batch.
    pub fn of(batch: &TrackBatch) -> Self {
        let h = &batch.header;
        Self {
            stream: h.stream,
            frame: h.frame,
            timestamp_ns: h.timestamp_ns,
            sent_ns: h.sent_ns,
            live: h.flags & FLAG_LIVE != 0,
            end: h.is_end(),
        }
    }
}

/// What an exporter counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ExportStats {
    /// Rows acknowledged (durable) by this exporter instance.
    pub acked_rows: u64,
    /// Rows written but not yet acknowledged.
    pub pending_rows: u64,
    /// Batches skipped because they were at or before the watermark.
    pub skipped_batches: u64,
    /// Trajectory rows left out because the track had no ground point.
    pub no_ground: u64,
    /// Hour files completed (renamed to their final names).
    pub files_completed: u64,
    /// Tracker restarts seen (new publisher or stream: ids offset).
    pub id_offsets: u64,
    /// Detection rows written (the optional detections file).
    pub detection_rows: u64,
    /// Batches whose detections were asked for but did not arrive (lost on the way): their
    /// frames have no detection rows.
    pub missing_detections: u64,
    /// Completed files deleted by the disk budget, by [`budget::Reason`] (budget, low space
    /// shipped, low space unshipped).
    pub deleted: [u64; 3],
}

/// The exporter of one folder.
pub struct Exporter {
    dir: PathBuf,
    options: ExportOptions,
    journal: File,
    committed: Option<Commit>,
    /// State as of the last batch written (becomes the next commit).
    state: Commit,
    open: Option<Hour>,
    last_sync: Instant,
    /// Wall-clock send time of the newest batch written, and of the newest acknowledged.
    written_sent_ns: u64,
    acked_sent_ns: u64,
    seen_origin: bool,
    /// Something was written since the last commit.
    dirty: bool,
    headings: Headings,
    /// The journal record being written (reused).
    record: String,
    line: String,
    stats: ExportStats,
    last_budget: Instant,
}

fn io_err(path: &Path, what: &str, e: std::io::Error) -> anyhow::Error {
    anyhow::anyhow!("export {}: cannot {what}: {e}", path.display())
}

fn sync_dir(dir: &Path) -> std::io::Result<()> {
    File::open(dir)?.sync_all()
}

impl Exporter {
    /// Opens (creating if needed) the export folder and recovers from an earlier crash.
    pub fn open(dir: &Path, options: ExportOptions) -> anyhow::Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, "create the folder", e))?;
        let jpath = dir.join(JOURNAL);
        let mut journal = OpenOptions::new()
            .read(true)
            .append(true)
            .create(true)
            .open(&jpath)
            .map_err(|e| io_err(&jpath, "open the journal", e))?;
        let mut text = Vec::new();
        journal.read_to_end(&mut text).map_err(|e| io_err(&jpath, "read the journal", e))?;
        let last = last_record(&text);
        let good_len = last.map_or(0, |(_, n)| n);
        if good_len != text.len() {
            tracing::warn!(
                journal = %jpath.display(),
                cut = text.len() - good_len,
                "journal ends in a torn or bad record; cut back to the last good commit"
            );
            journal.set_len(good_len as u64).map_err(|e| io_err(&jpath, "truncate the journal", e))?;
            journal.sync_all().map_err(|e| io_err(&jpath, "fsync the journal", e))?;
        }
        let committed = last.map(|(c, _)| c);
        let mut open = None;
        let mut keep: Vec<PathBuf> = Vec::new();
        if let Some(c) = committed.filter(|c| !c.done) {
            let csv = Self::recover_file(dir, "trajectories", "csv", &c, c.csv_len, &mut keep)?;
            let mot = Self::recover_file(dir, "tracks", "txt", &c, c.mot_len, &mut keep)?;
            let det = Self::recover_file(dir, "detections", "txt", &c, c.det_len, &mut keep)?;
            if csv.is_some() || mot.is_some() || det.is_some() {
                open = Some(Hour { hour: c.hour, csv, mot, det });
            }
        }
        // Partial files no commit names hold only unacknowledged rows.
        for entry in std::fs::read_dir(dir).map_err(|e| io_err(dir, "list the folder", e))?.flatten() {
            let path = entry.path();
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            if name.ends_with(PARTIAL) && !keep.contains(&path) {
                tracing::info!(file = %path.display(), "removing an uncommitted partial file");
                std::fs::remove_file(&path).map_err(|e| io_err(&path, "remove", e))?;
            }
        }
        let state = committed.unwrap_or_default();
        let mut exporter = Self {
            dir: dir.to_path_buf(),
            options,
            journal,
            committed,
            state: Commit { done: false, ..state },
            open,
            last_sync: Instant::now(),
            written_sent_ns: 0,
            acked_sent_ns: 0,
            seen_origin: false,
            dirty: false,
            headings: Headings::new(),
            record: String::with_capacity(256),
            line: String::with_capacity(256),
            stats: ExportStats::default(),
            last_budget: Instant::now(),
        };
        exporter.apply_budget();
        Ok(exporter)
    }

    /// Apply the disk budget now (a failure is logged: it must not stop the export).
    fn apply_budget(&mut self) {
        self.last_budget = Instant::now();
        if !self.options.budget.is_on() {
            return;
        }
        match budget::enforce(&self.dir, self.options.budget) {
            Ok(gone) => {
                for d in gone {
                    self.stats.deleted[d.reason as usize] += 1;
                }
            }
            Err(e) => tracing::warn!(dir = %self.dir.display(), "disk budget: {e}"),
        }
    }

    fn recover_file(
        dir: &Path,
        prefix: &str,
        ext: &str,
        c: &Commit,
        len: u64,
        keep: &mut Vec<PathBuf>,
    ) -> anyhow::Result<Option<Output>> {
        if len == 0 {
            return Ok(None);
        }
        let name = hour_file(prefix, ext, c.live, c.stream, c.hour);
        let partial = dir.join(format!("{name}{PARTIAL}"));
        if !partial.exists() {
            // Renamed to its final name after the commit: that hour is complete.
            return Ok(None);
        }
        let have = std::fs::metadata(&partial).map_err(|e| io_err(&partial, "stat", e))?.len();
        if have < len {
            anyhow::bail!(
                "export {}: {have} bytes on disk but {len} were committed (the folder was changed by hand?)",
                partial.display()
            );
        }
        if have > len {
            tracing::warn!(file = %partial.display(), cut = have - len, "cutting uncommitted rows");
        }
        keep.push(partial.clone());
        Ok(Some(Output::reopen(partial.clone(), len).map_err(|e| io_err(&partial, "reopen", e))?))
    }

    /// The last durable commit (the watermark), if any.
    pub fn committed(&self) -> Option<&Commit> {
        self.committed.as_ref()
    }

    /// What this exporter counted.
    pub fn stats(&self) -> ExportStats {
        self.stats
    }

    /// Rows acknowledged by this instance.
    pub fn acked_rows(&self) -> u64 {
        self.stats.acked_rows
    }

    /// Seconds between the newest batch written and the newest acknowledged (by send time).
    pub fn lag_seconds(&self) -> f64 {
        self.written_sent_ns.saturating_sub(self.acked_sent_ns) as f64 * 1e-9
    }

    /// Writes one batch from the tracker `origin` (the pipeline's adapter of [`write`](Self::write)).
    pub fn push(&mut self, batch: &TrackBatch, origin: u128) -> anyhow::Result<()> {
        self.write(FrameMeta::of(batch), batch.as_slice(), None, origin)
    }

    /// As [`push`](Self::push), with the detector's batch of the same frame (`None` when it was
    /// lost: counted) for the detections file; a batch of another frame or stream counts as lost.
    pub fn push_with_detections(
        &mut self,
        batch: &TrackBatch,
        detections: Option<&DetectionBatch>,
        origin: u128,
    ) -> anyhow::Result<()> {
        let (frame, stream) = (batch.header.frame, batch.header.stream);
        let dets = detections.filter(|d| d.header.frame == frame && d.header.stream == stream).map(|d| d.as_slice());
        self.write(FrameMeta::of(batch), batch.as_slice(), Some(dets), origin)
    }

    /// Writes one frame's confirmed track rows from the tracker `origin`; commits when the
    /// interval has passed. `detections`: `None` when the detections file is not fed, `Some(None)`
    /// when the frame's detections were lost (counted), else the detector's rows of this frame,
    /// which go into the same hour and the same commits as its track rows, so they share the
    /// watermark: after a crash neither is lost or written twice. A frame with `end` set
    /// completes the stream's files.
    pub fn write(
        &mut self,
        meta: FrameMeta,
        rows: &[TrackMsg],
        detections: Option<Option<&[DetectionMsg]>>,
        origin: u128,
    ) -> anyhow::Result<()> {
        let live = meta.live;
        if meta.end {
            return self.finish();
        }
        // At or before the watermark of this stream: already written (a resumed source, or a
        // tracker that replays); never write a row twice.
        let have_state = self.seen_origin || self.committed.is_some();
        if have_state && meta.stream == self.state.stream && meta.frame <= self.state.frame {
            self.stats.skipped_batches += 1;
            return Ok(());
        }
        if origin != self.state.origin || meta.stream != self.state.stream {
            let restart = self.state.origin != 0 || self.state.stream != 0;
            if restart && self.state.max_id > 0 {
                self.state.offset = self.state.max_id;
                self.stats.id_offsets += 1;
            }
            self.state.origin = origin;
            self.state.stream = meta.stream;
        }
        self.seen_origin = true;
        let hour = meta.timestamp_ns / HOUR_NS;
        if self.open.as_ref().is_some_and(|h| h.hour != hour || self.state.live != live) {
            self.complete_hour()?;
        }
        self.state.live = live;
        if self.open.is_none() {
            self.start_hour(hour, live, meta.stream)?;
        }
        self.state.hour = hour;
        self.state.frame = meta.frame;
        if self.options.mot_detections {
            match detections.flatten() {
                Some(d) => self.write_detections(meta.frame, d)?,
                None => self.stats.missing_detections += 1,
            }
        }
        for row in rows {
            self.write_row(row)?;
        }
        self.written_sent_ns = self.written_sent_ns.max(meta.sent_ns);
        if self.options.fsync_interval.is_zero() || self.last_sync.elapsed() >= self.options.fsync_interval {
            self.commit()?;
        }
        Ok(())
    }

    /// Commits what is pending when the interval has passed (call while idle).
    pub fn tick(&mut self) -> anyhow::Result<()> {
        if self.dirty && self.last_sync.elapsed() >= self.options.fsync_interval {
            self.commit()?;
        }
        if self.last_budget.elapsed() >= BUDGET_EVERY {
            self.apply_budget();
        }
        Ok(())
    }

    fn start_hour(&mut self, hour: u64, live: bool, stream: u64) -> anyhow::Result<()> {
        let make = |on: bool, prefix: &str, ext: &str, header: &str| -> anyhow::Result<Option<Output>> {
            if !on {
                return Ok(None);
            }
            let path = self.dir.join(format!("{}{PARTIAL}", hour_file(prefix, ext, live, stream, hour)));
            Ok(Some(Output::create(path.clone(), header).map_err(|e| io_err(&path, "create", e))?))
        };
        let csv = make(self.options.trajectories, "trajectories", "csv", &csv_header())?;
        let mot = make(self.options.mot, "tracks", "txt", "")?;
        let det = make(self.options.mot_detections, "detections", "txt", "")?;
        self.open = Some(Hour { hour, csv, mot, det });
        Ok(())
    }

    fn write_row(&mut self, row: &TrackMsg) -> anyhow::Result<()> {
        let id = row.id.saturating_add(self.state.offset);
        self.state.max_id = self.state.max_id.max(id);
        let class = RoadUserClass::from_code(i64::from(row.class)).unwrap_or(RoadUserClass::Pedestrian);
        let frame_id = row.frame + 1;
        let Some(hour) = self.open.as_mut() else { return Ok(()) };
        let mut wrote = false;
        if let Some(out) = hour.csv.as_mut() {
            let [x, y] = row.ground;
            let [vx, vy] = row.velocity;
            if x.is_finite() && y.is_finite() {
                let (vx, vy) = if vx.is_finite() && vy.is_finite() { (vx, vy) } else { (0.0, 0.0) };
                let psi = self.headings.update(id, f64::from(vx), f64::from(vy));
                let (length, width) = class.footprint_m();
                self.line.clear();
                let _ = write!(
                    self.line,
                    "{id},{frame_id},{},{},{x:.3},{y:.3},{vx:.3},{vy:.3},{psi:.4},{length},{width}",
                    row.timestamp_ns / 1_000_000,
                    class.name()
                );
                if out.uncertainty {
                    // σ empty where the tracker does not know it; observed 0 for a filled-in row
                    let sigma = SigmaField(Some(f64::from(row.sigma_m)));
                    let _ = write!(self.line, ",{sigma},{}", u8::from(row.filled == 0));
                }
                self.line.push('\n');
                out.writer.write_all(self.line.as_bytes()).map_err(|e| io_err(&out.path, "write", e))?;
                out.len += self.line.len() as u64;
                out.rows += 1;
                wrote = true;
            } else {
                self.stats.no_ground += 1;
            }
        }
        if let Some(out) = hour.mot.as_mut() {
            let [bx, by, bw, bh] = row.bbox;
            self.line.clear();
            let _ = writeln!(self.line, "{frame_id},{id},{bx:.2},{by:.2},{bw:.2},{bh:.2},1,{},-1,-1", class.code());
            out.writer.write_all(self.line.as_bytes()).map_err(|e| io_err(&out.path, "write", e))?;
            out.len += self.line.len() as u64;
            out.rows += 1;
            wrote = true;
        }
        if wrote {
            self.stats.pending_rows += 1;
            self.dirty = true;
        }
        Ok(())
    }

    /// The detection rows of one frame: `frame, -1, box, score, class code (-1: none), -1, -1`.
    fn write_detections(&mut self, frame: u64, detections: &[DetectionMsg]) -> anyhow::Result<()> {
        let Some(out) = self.open.as_mut().and_then(|h| h.det.as_mut()) else { return Ok(()) };
        let frame_id = frame + 1;
        for d in detections {
            let [bx, by, bw, bh] = d.bbox;
            let class = d.class().map_or(-1, |c| i64::from(c.code()));
            self.line.clear();
            let _ = writeln!(self.line, "{frame_id},-1,{bx:.2},{by:.2},{bw:.2},{bh:.2},{:.4},{class},-1,-1", d.score);
            out.writer.write_all(self.line.as_bytes()).map_err(|e| io_err(&out.path, "write", e))?;
            out.len += self.line.len() as u64;
            out.rows += 1;
            self.stats.detection_rows += 1;
            self.dirty = true;
        }
        Ok(())
    }

    /// Makes everything written durable and appends a commit record: the rows are acknowledged.
    pub fn commit(&mut self) -> anyhow::Result<()> {
        if let Some(h) = self.open.as_mut() {
            for out in [h.csv.as_mut(), h.mot.as_mut(), h.det.as_mut()].into_iter().flatten() {
                out.sync().map_err(|e| io_err(&out.path, "fsync", e))?;
            }
        }
        let h = self.open.as_ref();
        self.state.csv_len = h.and_then(|h| h.csv.as_ref()).map_or(0, |o| o.len);
        self.state.mot_len = h.and_then(|h| h.mot.as_ref()).map_or(0, |o| o.len);
        self.state.det_len = h.and_then(|h| h.det.as_ref()).map_or(0, |o| o.len);
        self.state.rows += self.stats.pending_rows;
        self.append_record()?;
        self.stats.acked_rows += self.stats.pending_rows;
        self.stats.pending_rows = 0;
        self.dirty = false;
        self.acked_sent_ns = self.written_sent_ns;
        self.last_sync = Instant::now();
        Ok(())
    }

    fn append_record(&mut self) -> anyhow::Result<()> {
        self.state.write_line(&mut self.record);
        let jpath = || self.dir.join(JOURNAL);
        self.journal.write_all(self.record.as_bytes()).map_err(|e| io_err(&jpath(), "append to the journal", e))?;
        self.journal.sync_data().map_err(|e| io_err(&jpath(), "fsync the journal", e))?;
        self.committed = Some(self.state);
        Ok(())
    }

    /// Commits, then gives the open hour's files their final names (empty files are removed:
    /// a trajectory file without rows is an error for its readers).
    fn complete_hour(&mut self) -> anyhow::Result<()> {
        self.commit()?;
        let Some(hour) = self.open.take() else { return Ok(()) };
        for out in [hour.csv, hour.mot, hour.det].into_iter().flatten() {
            let final_path = out.final_path();
            let Output { path, writer, rows, .. } = out;
            drop(writer);
            if rows == 0 {
                std::fs::remove_file(&path).map_err(|e| io_err(&path, "remove", e))?;
            } else {
                std::fs::rename(&path, &final_path).map_err(|e| io_err(&path, "rename", e))?;
                self.stats.files_completed += 1;
            }
        }
        sync_dir(&self.dir).map_err(|e| io_err(&self.dir, "fsync the folder", e))?;
        // The hour is complete: the next record names no open files.
        self.state.csv_len = 0;
        self.state.mot_len = 0;
        self.state.det_len = 0;
        self.rotate_journal()?;
        self.apply_budget();
        Ok(())
    }

    /// Rewrites the journal to one record (through a temporary file renamed into place).
    fn rotate_journal(&mut self) -> anyhow::Result<()> {
        let jpath = self.dir.join(JOURNAL);
        let tmp = self.dir.join(format!("{JOURNAL}.tmp"));
        let line = self.state.line();
        (|| -> std::io::Result<()> {
            let mut f = File::create(&tmp)?;
            f.write_all(line.as_bytes())?;
            f.sync_all()?;
            std::fs::rename(&tmp, &jpath)?;
            sync_dir(&self.dir)
        })()
        .map_err(|e| io_err(&jpath, "rewrite the journal", e))?;
        self.journal = OpenOptions::new().append(true).open(&jpath).map_err(|e| io_err(&jpath, "reopen", e))?;
        self.committed = Some(self.state);
        Ok(())
    }

    /// The stream ended: commit, complete the open hour, and mark the journal done.
    pub fn finish(&mut self) -> anyhow::Result<()> {
        self.complete_hour()?;
        self.state.done = true;
        self.rotate_journal()?;
        self.state.done = false;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::BatchHeader;

    #[test]
    fn records_round_trip_and_reject_damage() {
        let c = Commit {
            hour: 7,
            live: true,
            stream: 0xabc,
            frame: 99,
            origin: 5,
            csv_len: 1234,
            rows: 8,
            ..Default::default()
        };
        let line = c.line();
        assert_eq!(Commit::parse(line.trim_end()), Some(c));
        assert!(line.starts_with("v2 "));
        // a record written before the detections file existed still reads
        let v1_body = format!("v1 7 1 {:016x} 99 {:032x} 1234 0 0 0 8 0", 0xabc, 5);
        let v1 = format!("{v1_body} {:08x}", fnv1a32(v1_body.as_bytes()));
        assert_eq!(Commit::parse(&v1), Some(c));
        let damaged = line.replace("1234", "1235");
        assert_eq!(Commit::parse(damaged.trim_end()), None);
        let text = format!("{line}{}", &line[..line.len() / 2]);
        assert_eq!(last_record(text.as_bytes()), Some((c, line.len())));
    }

    #[test]
    fn headings_hold_while_slow_and_start_at_the_first_known() {
        let mut h = Headings::new();
        // never moved: 0; then it moves north-east, stops (held), turns west
        assert_eq!(h.update(7, 0.1, 0.0), 0.0);
        assert_eq!(h.update(7, f64::NAN, 1.0), 0.0);
        let ne = std::f64::consts::FRAC_PI_4;
        assert!((h.update(7, 1.0, 1.0) - ne).abs() < 1e-12);
        assert!((h.update(7, 0.0, 0.0) - ne).abs() < 1e-12, "held while standing");
        assert!((h.update(7, -0.2, 0.1) - ne).abs() < 1e-12, "held while slower than 0.5 m/s");
        assert!((h.update(7, -2.0, 0.0) - std::f64::consts::PI).abs() < 1e-12);
        // tracks are apart; a new track in the same slot starts afresh
        assert_eq!(h.update(8, 0.0, 0.0), 0.0);
        assert_eq!(h.update(7 + HEADING_SLOTS as u32, 0.0, 0.0), 0.0);
    }

    #[test]
    fn hour_names() {
        // 2026-12-12 is day 20_799 since the epoch.
        assert_eq!(hour_file("trajectories", "csv", true, 0, 20_799 * 24 + 10), "trajectories-20261212T10.csv");
        assert_eq!(hour_file("trajectories", "csv", true, 0, 0), "trajectories-19700101T00.csv");
        assert_eq!(hour_file("tracks", "txt", false, 0x1f, 3), "tracks-000000000000001f-h0003.txt");
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
    }

    /// Rows carry the tracker's σ (3 decimals; empty when unknown) and the observed flag; the
    /// file reads back with both columns. An hour resumed from a partial file of an older version
    /// (no such columns) goes on in that file's own columns, so it stays readable.
    #[test]
    fn trajectory_rows_carry_sigma_and_observed_and_old_partials_keep_their_columns() {
        let dir = tempfile::tempdir().unwrap();
        let options = ExportOptions {
            trajectories: true,
            mot: false,
            mot_detections: false,
            fsync_interval: Duration::ZERO,
            budget: Default::default(),
        };
        let mut e = Exporter::open(dir.path(), options).unwrap();
        let mut b = TrackBatch {
            header: BatchHeader { frame: 0, timestamp_ns: 1_000_000_000, stream: 9, ..Default::default() },
            ..Default::default()
        };
        let row = TrackMsg { id: 1, class: 0, ground: [1.0, 2.0], velocity: [3.0, 0.0], ..Default::default() };
        b.push(TrackMsg { sigma_m: 0.25, ..row });
        b.push(TrackMsg { id: 2, filled: 1, ..row });
        e.push(&b, 1).unwrap();
        e.push(&TrackBatch { header: BatchHeader::end(1, 9, 0, 0), ..Default::default() }, 1).unwrap();
        drop(e);
        let csv = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .find(|p| p.extension().is_some_and(|x| x == "csv"))
            .unwrap();
        let t = vibe_shared::formats::trajectory::read_trajectories(&csv).unwrap();
        assert_eq!(t.extra_columns, UNCERTAINTY_COLUMNS);
        assert_eq!(t.rows[0].extra, ["0.250", "1"]);
        assert_eq!(t.rows[1].extra, ["", "0"]);
        for (header, want) in [(format!("{}\n", COLUMNS.join(",")), false), (csv_header(), true)] {
            let p = dir.path().join("x.partial");
            std::fs::write(&p, format!("{header}1,1,0,car,0,0,0,0,0,4.5,1.8\n")).unwrap();
            let len = std::fs::metadata(&p).unwrap().len();
            assert_eq!(Output::reopen(p, len).unwrap().uncertainty, want, "{header}");
        }
    }
}
