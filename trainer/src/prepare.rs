//! `vibe-train prepare`: from INTERACTION-format trajectory CSV (from any source) to clean
//! train / validation / test files, and a report of what was dropped and why.
//! The steps (read, check, split by time, smooth and resample, write) are `docs/prepare.md`,
//! included below.
#![doc = include_str!("../../docs/prepare.md")]
#![warn(missing_docs)]

pub mod checks;
pub mod filter;
pub mod uncertainty;

use crate::sim::grid::EdgeGrid;
use crate::sim::record::{track_refusal, RecordingLimits};
use anyhow::{bail, Context as _, Result};
pub use checks::{ClassLimits, CollisionScope, KinematicChecks, Reason};
pub use filter::Smoothing;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use vibe_shared::formats::scene::Scene;
use vibe_shared::formats::trajectory::{self, TrajectoryRow, TrajectoryTable};
use vibe_shared::{RoadUserClass, TrajectoryPoint};

/// The highest frame rate `prepare` takes or makes, Hz (timestamps are whole milliseconds).
pub const MAX_RATE_HZ: f64 = 1000.0;

/// The split files, in order.
pub const SPLITS: [&str; 3] = ["train", "validation", "test"];

/// Everything `prepare` can be told.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PrepareConfig {
    /// Frame rate of the inputs; `None`: inferred from each file's timestamps.
    pub fps: Option<f64>,
    /// Per-track checks.
    pub kinematics: KinematicChecks,
    /// Which agents the collision check compares.
    pub collisions: CollisionScope,
    /// Boxes are shrunk by this much on every side before the overlap test, metres.
    pub collision_shrink_m: f64,
    /// A vehicle may be off-road (with a scene) this long before it is dropped, seconds.
    pub off_road_s: f64,
    /// A vehicle's centre is off-road only this far beyond the drivable surface, metres (the
    /// simulator's default tolerance).
    pub offroad_tolerance_m: f64,
    /// Smoothing of the kept tracks.
    pub smoothing: Smoothing,
    /// Resample the kept tracks to this rate, Hz.
    pub resample_hz: Option<f64>,
    /// Fractions of each recording's time for train, validation and test (sum 1).
    pub fractions: [f64; 3],
    /// Rows whose position σ (the edge's `pos_sigma_m` column) is above this are cut out
    /// ([`uncertainty`]); `None`: none are.
    pub max_sigma_m: Option<f64>,
}

impl Default for PrepareConfig {
    fn default() -> Self {
        Self {
            fps: None,
            kinematics: KinematicChecks::default(),
            collisions: CollisionScope::Vehicles,
            collision_shrink_m: 0.0,
            off_road_s: 1.0,
            offroad_tolerance_m: crate::sim::world::DEFAULT_OFFROAD_TOLERANCE_M,
            smoothing: Smoothing::None,
            resample_hz: None,
            fractions: [0.7, 0.15, 0.15],
            max_sigma_m: None,
        }
    }
}

impl PrepareConfig {
    /// Check the settings; errors name the setting.
    pub fn validate(&self) -> Result<()> {
        let positive = |name: &str, v: f64| -> Result<()> {
            if !(v.is_finite() && v > 0.0) {
                bail!("{name} = {v}: must be a positive number");
            }
            Ok(())
        };
        for (name, rate) in [("fps", self.fps), ("resample_hz", self.resample_hz)] {
            if let Some(f) = rate {
                positive(name, f)?;
                if f > MAX_RATE_HZ {
                    bail!("{name} = {f}: above {MAX_RATE_HZ} Hz");
                }
            }
        }
        positive("max_gap_s", self.kinematics.max_gap_s)?;
        if let Some(m) = self.max_sigma_m {
            positive("max_sigma_m", m)?;
        }
        positive("window_s", self.kinematics.window_s)?;
        if !(self.kinematics.jump_slack_m.is_finite() && self.kinematics.jump_slack_m >= 0.0) {
            bail!("jump_slack_m = {}: must be ≥ 0", self.kinematics.jump_slack_m);
        }
        if !(self.off_road_s.is_finite() && self.off_road_s >= 0.0) {
            bail!("off_road_s = {}: must be ≥ 0", self.off_road_s);
        }
        if !(self.offroad_tolerance_m.is_finite() && self.offroad_tolerance_m >= 0.0) {
            bail!("offroad_tolerance_m = {}: must be ≥ 0", self.offroad_tolerance_m);
        }
        if !(self.collision_shrink_m.is_finite() && self.collision_shrink_m >= 0.0) {
            bail!("collision_shrink_m = {}: must be ≥ 0", self.collision_shrink_m);
        }
        let f = self.fractions;
        if f.iter().any(|v| !v.is_finite() || *v < 0.0) || f[0] <= 0.0 || (f.iter().sum::<f64>() - 1.0).abs() > 1e-6 {
            bail!(
                "fractions = {f:?}: each must be ≥ 0 (a zero fraction writes no file for that split), the training \
                 fraction > 0, and they must sum to 1"
            );
        }
        Ok(())
    }
}

/// Parse `A,B,C` split fractions.
pub fn parse_fractions(text: &str) -> Result<[f64; 3]> {
    let parts: Vec<&str> = text.split(',').collect();
    let [a, b, c] = parts.as_slice() else { bail!("--split: expected TRAIN,VAL,TEST fractions, got {text:?}") };
    let num = |s: &str| s.trim().parse::<f64>().with_context(|| format!("--split: not a number: {s:?}"));
    Ok([num(a)?, num(b)?, num(c)?])
}

/// One track of one recording, its rows sorted by frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// The track id in its recording.
    pub key: u32,
    /// Its rows.
    pub rows: Vec<TrajectoryPoint>,
}

/// One input file, read and grouped by track.
#[derive(Debug, Clone)]
pub struct Recording {
    /// Where it came from.
    pub path: PathBuf,
    /// Its frame rate, Hz.
    pub fps: f64,
    /// Rows read.
    pub rows: usize,
    /// Its tracks, by id.
    pub tracks: Vec<Track>,
    /// The edge's uncertainty columns, when the file has them.
    pub uncertainty: Option<uncertainty::Uncertainty>,
}

/// Group points by track, each sorted by frame.
pub fn tracks_of(points: impl IntoIterator<Item = TrajectoryPoint>) -> Vec<Track> {
    let mut by: BTreeMap<u32, Vec<TrajectoryPoint>> = BTreeMap::new();
    for p in points {
        by.entry(p.track_id).or_default().push(p);
    }
    by.into_iter()
        .map(|(key, mut rows)| {
            rows.sort_by_key(|p| p.frame_id);
            Track { key, rows }
        })
        .collect()
}

/// The frame rate of a set of tracks: 1000 / the median of Δtimestamp_ms / Δframe_id over
/// consecutive rows; `None` when no track has two rows with increasing timestamps.
pub fn infer_fps(tracks: &[Track]) -> Option<f64> {
    let mut steps: Vec<f64> = tracks
        .iter()
        .flat_map(|t| t.rows.windows(2))
        .filter_map(|w| {
            let df = f64::from(w[1].frame_id) - f64::from(w[0].frame_id);
            let dt = w[1].timestamp_ms as f64 - w[0].timestamp_ms as f64;
            (df > 0.0 && dt > 0.0).then_some(dt / df)
        })
        .collect();
    if steps.is_empty() {
        return None;
    }
    steps.sort_by(f64::total_cmp);
    let m = steps[steps.len() / 2];
    let fps = 1000.0 / m;
    // timestamps are whole milliseconds: 15 Hz reads as 66/67 ms; snap to a whole rate when close
    Some(if (fps - fps.round()).abs() < 0.02 * fps { fps.round() } else { fps })
}

/// Read one input file.
pub fn read_recording(path: &Path, fps: Option<f64>) -> Result<Recording> {
    let table = trajectory::read_trajectories(path)?;
    let rows = table.rows.len();
    let uncertainty = uncertainty::Uncertainty::of_table(&table, path)?;
    let tracks = tracks_of(table.rows.into_iter().map(|r| r.point));
    let fps = match fps {
        Some(f) => f,
        None => infer_fps(&tracks).with_context(|| {
            format!("{}: cannot infer the frame rate (no track has two timed rows); give --fps", path.display())
        })?,
    };
    Ok(Recording { path: path.to_path_buf(), fps, rows, tracks, uncertainty })
}

/// One dropped track (or piece of one), for the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Dropped {
    /// The input file.
    pub file: String,
    /// The track id in that file.
    pub track_id: u32,
    /// Its class.
    pub class: RoadUserClass,
    /// Its rows.
    pub rows: usize,
    /// Why.
    #[serde(flatten)]
    pub reason: Reason,
}

/// One written split.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitSummary {
    /// `train`, `validation` or `test`.
    pub name: String,
    /// The file written.
    pub file: String,
    /// Tracks (pieces) in it.
    pub tracks: usize,
    /// Rows in it.
    pub rows: usize,
    /// Its first and last frame id (as written).
    pub frames: (u32, u32),
    /// Per input recording: the frame window `[first, last]` it took from that recording (ids of
    /// the input file, before any resampling).
    pub windows: Vec<(String, u32, u32)>,
}

/// One input, for the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InputSummary {
    /// The file.
    pub file: String,
    /// Frame rate used, Hz.
    pub fps: f64,
    /// Tracks read.
    pub tracks: usize,
    /// Rows read.
    pub rows: usize,
}

/// What `prepare` did: the JSON summary (and the source of the Markdown report).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PrepareSummary {
    /// The inputs.
    pub inputs: Vec<InputSummary>,
    /// The scene used for the off-road check, if any.
    pub scene: Option<String>,
    /// The settings.
    pub config: PrepareConfig,
    /// Tracks read, over all inputs.
    pub tracks_in: usize,
    /// Tracks dropped by the checks (pieces dropped after cutting not counted).
    pub tracks_dropped: usize,
    /// `tracks_dropped / tracks_in`.
    pub fraction_dropped: f64,
    /// Rows of the dropped tracks / rows read.
    pub fraction_rows_dropped: f64,
    /// Dropped tracks per reason.
    pub by_reason: BTreeMap<String, usize>,
    /// Dropped tracks per input file and reason.
    pub by_file: BTreeMap<String, BTreeMap<String, usize>>,
    /// Dropped tracks per class (over tracks of that class read).
    pub by_class: BTreeMap<String, (usize, usize)>,
    /// Per class, the largest speed (m/s), acceleration (m/s²) and jerk (m/s³) of the kept tracks,
    /// as the checks measure them (before smoothing): how close the data come to the limits.
    pub extremes_kept: BTreeMap<String, [f64; 3]>,
    /// Tracks cut at a split boundary.
    pub tracks_cut: usize,
    /// Every dropped track, with its reason and frame.
    pub dropped: Vec<Dropped>,
    /// The splits written.
    pub splits: Vec<SplitSummary>,
}

/// The kept and split data before writing: per split, its rows and the windows it took.
struct Splits {
    rows: [Vec<TrajectoryRow>; 3],
    windows: [Vec<(String, u32, u32)>; 3],
    extra_columns: Vec<String>,
    cut: usize,
}

/// Run the checks on one recording: the kept tracks and the dropped ones.
pub fn check_recording(
    rec: &Recording,
    scene: Option<&Scene>,
    cfg: &PrepareConfig,
) -> (Vec<Track>, Vec<(Track, Reason)>) {
    let road = scene.and_then(|s| EdgeGrid::new(s, 2.0));
    let mut dropped: Vec<(Track, Reason)> = Vec::new();
    let mut kept: Vec<Track> = Vec::new();
    for t in &rec.tracks {
        let sigma_m = rec.uncertainty.as_ref().and_then(|u| u.median_sigma(&t.rows));
        let problem = checks::kinematic_problem(&t.rows, rec.fps, &cfg.kinematics, sigma_m).or_else(|| {
            road.as_ref().and_then(|r| checks::off_road(&t.rows, r, cfg.offroad_tolerance_m, cfg.off_road_s))
        });
        match problem {
            Some(reason) => dropped.push((t.clone(), reason)),
            None => kept.push(t.clone()),
        }
    }
    // collisions among the tracks that passed (a teleporting track would collide by accident)
    let hits = checks::collisions(&kept, cfg.collisions, cfg.collision_shrink_m);
    let (collided, kept): (Vec<Track>, Vec<Track>) = kept.into_iter().partition(|t| hits.contains_key(&t.key));
    for t in collided {
        let reason = hits[&t.key].clone();
        dropped.push((t, reason));
    }
    dropped.sort_by_key(|(t, _)| t.key);
    (kept, dropped)
}

/// The frame windows `[start, end)` of the three splits of frames `first..=last` (u64: the end
/// of a window may be one past `u32::MAX`).
pub fn split_bounds(first: u32, last: u32, fractions: [f64; 3]) -> [(u64, u64); 3] {
    let (first, last) = (u64::from(first), u64::from(last.max(first)));
    let n = (last - first + 1) as f64;
    let b1 = first + (n * fractions[0]).round() as u64;
    let b2 = first + (n * (fractions[0] + fractions[1])).round() as u64;
    let end = last + 1;
    let (b1, b2) = (b1.min(end), b2.min(end).max(b1.min(end)));
    [(first, b1), (b1, b2), (b2, end)]
}

fn file_name(p: &Path) -> String {
    p.display().to_string()
}

/// Run `prepare` over `inputs`, writing into `out`.
pub fn run(inputs: &[PathBuf], scene: Option<&Path>, out: &Path, cfg: &PrepareConfig) -> Result<PrepareSummary> {
    cfg.validate()?;
    if inputs.is_empty() {
        bail!("no input trajectory files");
    }
    let scene_map = scene.map(vibe_shared::formats::scene::read_scene).transpose()?;
    let mut recordings = Vec::new();
    // pieces dropped by --max-sigma, per recording, and the rows it cut
    let mut uncertain: Vec<(Vec<(Track, Reason)>, usize)> = Vec::new();
    for p in inputs {
        let mut rec = read_recording(p, cfg.fps)?;
        let cut = match (cfg.max_sigma_m, rec.uncertainty.as_mut()) {
            (Some(m), Some(u)) => u.cut(&mut rec.tracks, m)?,
            (Some(_), None) => bail!(
                "--max-sigma: {} has no {} columns (the edge writes them since 2026-12-24)",
                p.display(),
                trajectory::UNCERTAINTY_COLUMNS.join(" and ")
            ),
            (None, _) => (Vec::new(), 0),
        };
        uncertain.push(cut);
        recordings.push(rec);
    }
    // the uncertainty columns go on when every input has them and rows keep their frames
    let keep_uncertainty = cfg.resample_hz.is_none() && recordings.iter().all(|r| r.uncertainty.is_some());
    let multi = recordings.len() > 1;
    if multi && cfg.resample_hz.is_none() {
        if let Some(r) = recordings.iter().find(|r| (r.fps - recordings[0].fps).abs() > 1e-9) {
            bail!(
                "{} is {} Hz but {} is {} Hz: a split file needs one frame rate (give --resample-hz)",
                r.path.display(),
                r.fps,
                recordings[0].path.display(),
                recordings[0].fps
            );
        }
    }
    let mut all_dropped: Vec<Dropped> = Vec::new();
    let mut splits = Splits {
        rows: Default::default(),
        windows: Default::default(),
        extra_columns: if multi { vec!["source_file".into(), "source_track_id".into()] } else { Vec::new() },
        cut: 0,
    };
    if keep_uncertainty {
        splits.extra_columns.extend(trajectory::UNCERTAINTY_COLUMNS.iter().map(|c| (*c).to_string()));
    }
    let mut next_id: [u32; 3] = [1, 1, 1];
    // where the next recording starts in each split (multi-input only)
    let mut next_start_ms: [i64; 3] = [0; 3];
    let mut by_class: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    let mut rows_in = 0usize;
    let mut rows_dropped = 0usize;
    let mut extremes: BTreeMap<String, [f64; 3]> = BTreeMap::new();

    for (rec, (uncertain, cut_rows)) in recordings.iter().zip(uncertain) {
        rows_in += rec.rows;
        let (kept, mut dropped) = check_recording(rec, scene_map.as_ref(), cfg);
        rows_dropped += cut_rows;
        dropped.extend(uncertain);
        for (class, m) in checks::extremes(&kept, rec.fps, cfg.kinematics.window_s) {
            let e = extremes.entry(class.name().to_string()).or_insert([0.0; 3]);
            for (a, b) in e.iter_mut().zip(m) {
                *a = a.max(b);
            }
        }
        for t in rec.tracks.iter() {
            by_class.entry(t.rows[0].agent_type.name().to_string()).or_default().1 += 1;
        }
        for (t, reason) in dropped {
            let class = t.rows.first().map_or(RoadUserClass::Car, |p| p.agent_type);
            by_class.entry(class.name().to_string()).or_default().0 += 1;
            rows_dropped += t.rows.len();
            all_dropped.push(Dropped {
                file: file_name(&rec.path),
                track_id: t.key,
                class,
                rows: t.rows.len(),
                reason,
            });
        }
        // split windows on the recording's frame range (of the kept tracks; all tracks if none)
        let frames = || kept.iter().flat_map(|t| t.rows.iter().map(|p| p.frame_id));
        let (Some(first), Some(last)) = (frames().min(), frames().max()) else { continue };
        let bounds = split_bounds(first, last, cfg.fractions);
        for (s, &(a, b)) in bounds.iter().enumerate() {
            if b > a {
                splits.windows[s].push((file_name(&rec.path), a as u32, (b - 1) as u32));
            }
        }
        let mut pieces: [Vec<Track>; 3] = Default::default();
        for t in &kept {
            let mut in_splits = 0;
            for (s, &(a, b)) in bounds.iter().enumerate() {
                let rows: Vec<TrajectoryPoint> =
                    t.rows.iter().filter(|p| (a..b).contains(&u64::from(p.frame_id))).copied().collect();
                if rows.is_empty() {
                    continue;
                }
                in_splits += 1;
                if rows.len() < 2 {
                    all_dropped.push(Dropped {
                        file: file_name(&rec.path),
                        track_id: t.key,
                        class: rows[0].agent_type,
                        rows: 1,
                        reason: Reason::ShortAfterCut { frame: rows[0].frame_id },
                    });
                    continue;
                }
                pieces[s].push(Track { key: t.key, rows });
            }
            if in_splits > 1 {
                splits.cut += 1;
            }
        }
        for (s, list) in pieces.iter_mut().enumerate() {
            // shift of this recording in the split's timeline (multi-input only)
            let (first_ms, last_ms) = list
                .iter()
                .flat_map(|t| t.rows.iter().map(|p| p.timestamp_ms))
                .fold((i64::MAX, i64::MIN), |m, v| (m.0.min(v), m.1.max(v)));
            if list.is_empty() {
                continue;
            }
            let shift_ms = if multi { next_start_ms[s].saturating_sub(first_ms) } else { 0 };
            for t in list.iter_mut() {
                // by the rows as read (smoothing keeps the frames; a shift below renumbers them)
                let unc: Vec<[String; 2]> = match rec.uncertainty.as_ref().filter(|_| keep_uncertainty) {
                    Some(u) => t.rows.iter().map(|p| u.columns(t.key, p.frame_id)).collect(),
                    None => Vec::new(),
                };
                filter::smooth(&mut t.rows, cfg.smoothing);
                if let Some(hz) = cfg.resample_hz {
                    for p in t.rows.iter_mut() {
                        p.timestamp_ms = p.timestamp_ms.saturating_add(shift_ms);
                    }
                    t.rows = filter::resample(&t.rows, hz);
                } else if multi {
                    let fps = rec.fps;
                    for p in t.rows.iter_mut() {
                        p.timestamp_ms = p.timestamp_ms.saturating_add(shift_ms);
                        p.frame_id = (p.timestamp_ms as f64 * fps / 1000.0).round() as u32;
                    }
                }
                if t.rows.len() < 2 {
                    continue;
                }
                // the simulator's own rule, on the rows as written: train, eval and rollout
                // accept every track kept here
                let dt = 1.0 / cfg.resample_hz.unwrap_or(rec.fps);
                if let Some((frame, what)) = track_refusal(&t.rows, dt, &RecordingLimits::default()) {
                    rows_dropped += t.rows.len();
                    all_dropped.push(Dropped {
                        file: file_name(&rec.path),
                        track_id: t.key,
                        class: t.rows[0].agent_type,
                        rows: t.rows.len(),
                        reason: Reason::Unplayable { frame, what },
                    });
                    continue;
                }
                let new_id = if multi { next_id[s] } else { t.key };
                next_id[s] += 1;
                for (i, p) in t.rows.iter().enumerate() {
                    let point = TrajectoryPoint { track_id: new_id, ..*p };
                    let mut extra = if multi { vec![file_name(&rec.path), t.key.to_string()] } else { Vec::new() };
                    if let Some(u) = unc.get(i) {
                        extra.extend(u.iter().cloned());
                    }
                    splits.rows[s].push(TrajectoryRow { point, extra });
                }
            }
            if multi {
                // the next recording starts 10 s after this one's end
                next_start_ms[s] =
                    next_start_ms[s].saturating_add(last_ms.saturating_sub(first_ms)).saturating_add(10_000);
            }
        }
    }

    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut split_summaries = Vec::new();
    for (s, name) in SPLITS.iter().enumerate() {
        let mut rows = std::mem::take(&mut splits.rows[s]);
        if cfg.fractions[s] == 0.0 {
            continue;
        }
        if rows.is_empty() {
            bail!("the {name} split is empty: the input is too short or every track was dropped (see the fractions)");
        }
        rows.sort_by_key(|r| (r.point.frame_id, r.point.track_id));
        let frames = (
            rows.iter().map(|r| r.point.frame_id).min().unwrap_or(0),
            rows.iter().map(|r| r.point.frame_id).max().unwrap_or(0),
        );
        let tracks = rows.iter().map(|r| r.point.track_id).collect::<std::collections::BTreeSet<_>>().len();
        let path = out.join(format!("{name}.csv"));
        let n = rows.len();
        let table = TrajectoryTable { extra_columns: splits.extra_columns.clone(), rows };
        trajectory::write_trajectories(&path, &table)?;
        split_summaries.push(SplitSummary {
            name: name.to_string(),
            file: file_name(&path),
            tracks,
            rows: n,
            frames,
            windows: std::mem::take(&mut splits.windows[s]),
        });
    }

    let tracks_in: usize = recordings.iter().map(|r| r.tracks.len()).sum();
    let check_drops: Vec<&Dropped> =
        all_dropped.iter().filter(|d| !matches!(d.reason, Reason::ShortAfterCut { .. })).collect();
    let mut by_reason = BTreeMap::new();
    let mut by_file: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    for d in &all_dropped {
        *by_reason.entry(d.reason.name().to_string()).or_insert(0) += 1;
        *by_file.entry(d.file.clone()).or_default().entry(d.reason.name().to_string()).or_insert(0) += 1;
    }
    let summary = PrepareSummary {
        inputs: recordings
            .iter()
            .map(|r| InputSummary { file: file_name(&r.path), fps: r.fps, tracks: r.tracks.len(), rows: r.rows })
            .collect(),
        scene: scene.map(file_name),
        config: cfg.clone(),
        tracks_in,
        tracks_dropped: check_drops.len(),
        fraction_dropped: check_drops.len() as f64 / tracks_in.max(1) as f64,
        fraction_rows_dropped: rows_dropped as f64 / rows_in.max(1) as f64,
        by_reason,
        by_file,
        by_class,
        extremes_kept: extremes,
        tracks_cut: splits.cut,
        dropped: all_dropped,
        splits: split_summaries,
    };
    let json = serde_json::to_string_pretty(&summary).context("cannot serialise the summary")?;
    write(&out.join("prepare_summary.json"), &(json + "\n"))?;
    write(&out.join("prepare_report.md"), &report_markdown(&summary))?;
    Ok(summary)
}

fn write(path: &Path, text: &str) -> Result<()> {
    Ok(vibe_shared::output::write_atomic(path, text.as_bytes())?)
}

/// The human-readable report.
pub fn report_markdown(s: &PrepareSummary) -> String {
    let mut t = String::new();
    let _ = writeln!(t, "# prepare report\n");
    for i in &s.inputs {
        let _ = writeln!(t, "- input `{}`: {} tracks, {} rows, {} Hz", i.file, i.tracks, i.rows, i.fps);
    }
    if let Some(scene) = &s.scene {
        let _ = writeln!(t, "- scene `{scene}` (off-road check on)");
    }
    let _ = writeln!(
        t,
        "- dropped **{} of {} tracks ({:.2} %)**, {:.2} % of the rows; {} tracks cut at a split boundary\n",
        s.tracks_dropped,
        s.tracks_in,
        100.0 * s.fraction_dropped,
        100.0 * s.fraction_rows_dropped,
        s.tracks_cut
    );
    let _ = writeln!(t, "| reason | tracks |\n|---|---|");
    for (r, n) in &s.by_reason {
        let _ = writeln!(t, "| {r} | {n} |");
    }
    let _ = writeln!(t, "\n| file | reason | tracks |\n|---|---|---|");
    for (f, reasons) in &s.by_file {
        for (r, n) in reasons {
            let _ = writeln!(t, "| `{f}` | {r} | {n} |");
        }
    }
    let _ = writeln!(t, "\n| class | dropped | read |\n|---|---|---|");
    for (c, (d, n)) in &s.by_class {
        let _ = writeln!(t, "| {c} | {d} | {n} |");
    }
    let _ = writeln!(
        t,
        "\n| class | max speed (limit), m/s | max acceleration (limit), m/s² | max jerk (limit), m/s³ |\n|---|---|---|---|"
    );
    for (c, m) in &s.extremes_kept {
        let lim = c.parse::<RoadUserClass>().ok().and_then(|class| s.config.kinematics.limits.get(&class).copied());
        let lim = lim.unwrap_or(ClassLimits { max_speed: f64::NAN, max_accel: f64::NAN, max_jerk: f64::NAN });
        let _ = writeln!(
            t,
            "| {c} | {:.1} ({}) | {:.1} ({}) | {:.1} ({}) |",
            m[0], lim.max_speed, m[1], lim.max_accel, m[2], lim.max_jerk
        );
    }
    let _ = writeln!(
        t,
        "\n## Splits\n\n| split | file | tracks | rows | frames | windows of the inputs |\n|---|---|---|---|---|---|"
    );
    for sp in &s.splits {
        let w: Vec<String> = sp.windows.iter().map(|(f, a, b)| format!("{f} [{a}, {b}]")).collect();
        let _ = writeln!(
            t,
            "| {} | `{}` | {} | {} | {}–{} | {} |",
            sp.name,
            sp.file,
            sp.tracks,
            sp.rows,
            sp.frames.0,
            sp.frames.1,
            w.join("; ")
        );
    }
    let _ = writeln!(
        t,
        "\n## Dropped\n\n| file | track | class | rows | reason | frame | detail |\n|---|---|---|---|---|---|---|"
    );
    for d in &s.dropped {
        let frame = d.reason.frame().map_or("-".to_string(), |f| f.to_string());
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} | {} | {} |",
            d.file,
            d.track_id,
            d.class,
            d.rows,
            d.reason.name(),
            frame,
            d.reason.describe()
        );
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_bounds_cover_every_frame_once() {
        let b = split_bounds(1, 100, [0.7, 0.15, 0.15]);
        assert_eq!(b, [(1, 71), (71, 86), (86, 101)]);
        let b = split_bounds(5, 5, [0.7, 0.15, 0.15]);
        assert_eq!(b[0].0, 5);
        assert_eq!(b[2].1, 6);
        let b = split_bounds(u32::MAX - 99, u32::MAX, [0.7, 0.15, 0.15]);
        assert_eq!(b[2].1, 1 << 32);
    }

    #[test]
    fn fps_is_inferred_from_timestamps() {
        let rows = |dt: f64| -> Vec<TrajectoryPoint> {
            (0..30u32)
                .map(|f| TrajectoryPoint {
                    track_id: 1,
                    frame_id: f,
                    timestamp_ms: (f as f64 * dt).round() as i64,
                    agent_type: RoadUserClass::Car,
                    x: 0.0,
                    y: 0.0,
                    vx: 0.0,
                    vy: 0.0,
                    psi_rad: 0.0,
                    length: 4.5,
                    width: 1.8,
                })
                .collect()
        };
        assert_eq!(infer_fps(&tracks_of(rows(100.0))), Some(10.0));
        assert_eq!(infer_fps(&tracks_of(rows(1000.0 / 15.0))), Some(15.0));
        assert_eq!(infer_fps(&tracks_of(rows(40.0))), Some(25.0));
        assert_eq!(infer_fps(&tracks_of(rows(100.0).into_iter().take(1))), None);
    }

    #[test]
    fn config_is_checked() {
        assert!(PrepareConfig::default().validate().is_ok());
        let bad = PrepareConfig { fractions: [0.5, 0.5, 0.5], ..Default::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("fractions"));
        let bad = PrepareConfig { fps: Some(0.0), ..Default::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("fps"));
        assert_eq!(parse_fractions("0.8, 0.1,0.1").unwrap(), [0.8, 0.1, 0.1]);
        assert!(parse_fractions("0.8,0.2").is_err());
    }
}
