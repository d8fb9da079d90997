//! Running a tracker over a whole detection file, and offline interpolation across gaps.

use super::bytetrack::{ByteTrackConfig, ByteTracker};
use super::cmc::ImageMotion;
use super::deepsort::{DeepSortConfig, DeepSortTracker};
use super::ocsort::{OcSortConfig, OcSortTracker};
use super::vibe::Located;
use super::{
    FeatureTracker, FrameTracker, ImageSpace, IouConfig, IouTracker, Projector, SortConfig, SortTracker, ViBeConfig,
    ViBeTracker,
};
use vibe_calib::{BoxAnchor, Camera};
use vibe_shared::formats::mot::MotRow;
use vibe_shared::motion::HeadingHold;
use vibe_shared::{BBox, Detection, GroundPoint, RoadUserClass, Track};

/// Which tracker to run over a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TrackerKind {
    /// The ViBe tracker (image space).
    #[default]
    ViBe,
    /// The SORT baseline.
    Sort,
    /// The IOU-tracker baseline.
    Iou,
    /// Deep SORT (image space; with appearance features when given), the baseline with the
    /// same appearance model.
    DeepSort,
    /// ByteTrack (image space, its MOT17 settings, the lost-track buffer at the sequence's rate).
    ByteTrack,
    /// OC-SORT (image space, its repository's defaults).
    OcSort,
}

/// How to run a tracker over a file.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RunOptions {
    /// Which tracker.
    pub kind: TrackerKind,
    /// The ViBe tracker's configuration (the baselines use their own defaults; Deep SORT takes
    /// its `feature_dim`, `max_cosine` and `backfill`).
    pub vibe: ViBeConfig,
    /// Offline: fill gaps of up to this many seconds by interpolation (0: off), converted to
    /// frames at `vibe.frame_rate` ([`RunOptions::interpolate_frames`]).
    pub interpolate_s: f64,
}

impl RunOptions {
    /// The longest gap interpolation fills, in frames (`interpolate_s` at the frame rate).
    pub fn interpolate_frames(&self) -> u32 {
        self.vibe.frames(self.interpolate_s)
    }
}

/// Track `detections` (ordered by frame) in image space with the tracker `options` name,
/// calling `progress(frame, last)` after each frame; rows ordered by frame then id.
pub fn track_image_space(detections: &[Detection], options: &RunOptions, progress: impl FnMut(u32, u32)) -> Vec<Track> {
    track_detections(detections, options, ImageSpace, progress)
}

/// As [`track_image_space`], with the ViBe tracker in the space of `projector` (the ground
/// plane through a camera, say); the baselines always track in image space.
pub fn track_detections<P: Projector>(
    detections: &[Detection],
    options: &RunOptions,
    projector: P,
    progress: impl FnMut(u32, u32),
) -> Vec<Track> {
    track_detections_moving(detections, options, projector, &[], progress)
}

/// As [`track_detections`], with the camera's motion per frame (see [`run_sequence_moving`]):
/// the ViBe tracker in image space compensates it; the baselines and the ground plane ignore it.
pub fn track_detections_moving<P: Projector>(
    detections: &[Detection],
    options: &RunOptions,
    projector: P,
    motion: &[Option<ImageMotion>],
    progress: impl FnMut(u32, u32),
) -> Vec<Track> {
    let m = motion;
    let mut rows = match options.kind {
        TrackerKind::ViBe => {
            run_sequence_moving(&mut ViBeTracker::new(options.vibe, projector), detections, m, progress)
        }
        TrackerKind::Sort => run_sequence_moving(&mut SortTracker::new(SortConfig::default()), detections, m, progress),
        TrackerKind::Iou => run_sequence_moving(&mut IouTracker::new(IouConfig::default()), detections, m, progress),
        TrackerKind::DeepSort => {
            run_sequence_moving(&mut DeepSortTracker::new(deep_sort_config(options)), detections, m, progress)
        }
        TrackerKind::ByteTrack => {
            run_sequence_moving(&mut ByteTracker::new(byte_track_config(options)), detections, m, progress)
        }
        TrackerKind::OcSort => {
            run_sequence_moving(&mut OcSortTracker::new(OcSortConfig::default()), detections, m, progress)
        }
    };
    interpolate(&mut rows, options.interpolate_frames());
    rows
}

/// ByteTrack's MOT17 settings at the options' frame rate (`vibe.frame_rate`).
pub fn byte_track_config(options: &RunOptions) -> ByteTrackConfig {
    ByteTrackConfig { frame_rate: options.vibe.rate(), ..ByteTrackConfig::default() }
}

/// Deep SORT's defaults with the options' feature length, appearance threshold and backfill (so
/// that a comparison with the ViBe tracker uses the same appearance model the same way).
pub fn deep_sort_config(options: &RunOptions) -> DeepSortConfig {
    DeepSortConfig {
        feature_dim: options.vibe.feature_dim,
        max_cosine: options.vibe.max_cosine,
        backfill: options.vibe.backfill,
        ..DeepSortConfig::default()
    }
}

/// The box anchor of a class on the ground plane: a vehicle's box centre at half its class
/// height (the bottom edge of a vehicle's box is its nearest footprint edge, metres from its
/// centre), a pedestrian's or cyclist's foot point (better on PETS09-S2L1's real people: see
/// BENCHMARKS.md, "Calibration").
pub fn anchor_for(class: RoadUserClass) -> BoxAnchor {
    if class.is_vehicle() {
        BoxAnchor::CentreAtHalfHeight
    } else {
        BoxAnchor::BottomCentre
    }
}

/// The ground plane seen by a camera, for the ViBe tracker.
///
/// A box's ground point uses [`anchor_for`] its class (a pedestrian's when unknown). The
/// tracker's scale (`unit`, which its noises and gates are fractions of) is the larger of the
/// class height and how far the ground point moves when the box moves by its own height: the
/// pixel noise of a detection propagated through the camera, so a far box on a grazing ray gets
/// the metres of uncertainty it really has.
#[derive(Debug, Clone, Copy)]
pub struct CameraGround<'a> {
    camera: &'a Camera,
}

impl Projector for CameraGround<'_> {
    fn locate(&self, d: &Detection) -> Option<Located> {
        let class = d.class.unwrap_or(RoadUserClass::Pedestrian);
        let anchor = anchor_for(class);
        let g = self.camera.box_to_ground(&d.bbox, class, anchor).ok()?;
        let step = d.bbox.h / 20.0;
        let moved = BBox::new(d.bbox.x, d.bbox.y + step, d.bbox.w, d.bbox.h);
        let spread = self.camera.box_to_ground(&moved, class, anchor).ok().map_or(0.0, |q| 20.0 * q.distance(g));
        let unit = class.height_m().max(if spread.is_finite() { spread } else { 0.0 });
        let clipped = touches_border(&d.bbox, self.camera.image);
        (g.x.is_finite() && g.y.is_finite()).then_some(Located { position: [g.x, g.y], unit, clipped })
    }

    fn place(&self, last: &BBox, [x, y]: [f64; 2], class: Option<RoadUserClass>) -> BBox {
        let class = class.unwrap_or(RoadUserClass::Pedestrian);
        let g = GroundPoint::new(x, y);
        match anchor_for(class) {
            BoxAnchor::BottomCentre => match self.camera.project_ground(g, 0.0) {
                Ok(p) if p.u.is_finite() && p.v.is_finite() => {
                    BBox::new(p.u - 0.5 * last.w, p.v - last.h, last.w, last.h)
                }
                _ => *last,
            },
            BoxAnchor::CentreAtHalfHeight => match self.camera.project_ground(g, 0.5 * class.height_m()) {
                Ok(p) if p.u.is_finite() && p.v.is_finite() => {
                    BBox::new(p.u - 0.5 * last.w, p.v - 0.5 * last.h, last.w, last.h)
                }
                _ => *last,
            },
        }
    }

    fn on_ground(&self) -> bool {
        true
    }
}

/// How close (pixels) a box's edge must come to the image border to count as cut by it:
/// detectors clip their boxes to the frame, some a pixel or two short of it.
pub const BORDER_PX: f64 = 2.0;

/// Whether `b` reaches within [`BORDER_PX`] of the border of an image of `size`.
pub fn touches_border(b: &BBox, size: vibe_shared::formats::camera::ImageSize) -> bool {
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    b.x <= BORDER_PX || b.y <= BORDER_PX || b.x + b.w >= w - BORDER_PX || b.y + b.h >= h - BORDER_PX
}

/// The ground plane seen by `camera` (see [`CameraGround`]).
pub fn camera_ground(camera: &Camera) -> CameraGround<'_> {
    CameraGround { camera }
}

/// Ground-plane tracks as trajectory rows (INTERACTION columns) at `fps` frames per second:
/// positions in metres; velocity from the tracker (or, where it has none, from the neighbouring
/// rows); heading along the velocity while the agent moves faster than
/// [`MIN_HEADING_SPEED`](vibe_shared::motion::MIN_HEADING_SPEED) and held while it is slower (the first
/// moving heading before that: [`HeadingHold`], as the exporter does); the class's footprint as length × width.
/// Rows without a ground point are left out. Sorted by track, then frame.
pub fn tracks_to_trajectories(tracks: &[Track], fps: f64) -> Vec<vibe_shared::TrajectoryPoint> {
    trajectory_rows(tracks, fps).into_iter().map(|(p, _)| p).collect()
}

/// As [`tracks_to_trajectories`], as a table with the uncertainty columns
/// ([`UNCERTAINTY_COLUMNS`](vibe_shared::formats::trajectory::UNCERTAINTY_COLUMNS): the position's
/// 1-σ in metres, empty where the tracker does not know it, and `observed` 1 or 0), as the
/// exporter writes them.
pub fn tracks_to_table(tracks: &[Track], fps: f64) -> vibe_shared::formats::trajectory::TrajectoryTable {
    use vibe_shared::formats::trajectory::{SigmaField, TrajectoryRow, TrajectoryTable, UNCERTAINTY_COLUMNS};
    let rows = trajectory_rows(tracks, fps)
        .into_iter()
        .map(|(point, t)| TrajectoryRow {
            point,
            extra: vec![SigmaField(t.sigma_m).to_string(), u8::from(t.observed).to_string()],
        })
        .collect();
    TrajectoryTable { extra_columns: UNCERTAINTY_COLUMNS.iter().map(|c| (*c).to_string()).collect(), rows }
}

fn trajectory_rows(tracks: &[Track], fps: f64) -> Vec<(vibe_shared::TrajectoryPoint, &Track)> {
    let mut rows: Vec<&Track> = tracks.iter().filter(|t| t.ground.is_some()).collect();
    rows.sort_by_key(|t| (t.id, t.frame));
    let mut out = Vec::with_capacity(rows.len());
    let fps = if fps.is_finite() && fps > 0.0 { fps } else { 15.0 };
    for run in rows.chunk_by(|a, b| a.id == b.id) {
        let g: Vec<GroundPoint> = run.iter().map(|t| t.ground.expect("filtered")).collect();
        let vel: Vec<(f64, f64)> = (0..run.len())
            .map(|i| {
                run[i].velocity.unwrap_or_else(|| {
                    let (a, b) = (i.saturating_sub(1), (i + 1).min(run.len() - 1));
                    let dt = (run[b].frame as f64 - run[a].frame as f64) / fps;
                    if dt > 0.0 {
                        ((g[b].x - g[a].x) / dt, (g[b].y - g[a].y) / dt)
                    } else {
                        (0.0, 0.0)
                    }
                })
            })
            .collect();
        // offline, the first moving heading is known before the track moves
        let first = vel.iter().find_map(|&(vx, vy)| HeadingHold::moving(vx, vy));
        let mut heading = HeadingHold::new(first);
        for (i, t) in run.iter().enumerate() {
            let (vx, vy) = vel[i];
            let psi = heading.update(vx, vy);
            let class = t.class.unwrap_or(RoadUserClass::Pedestrian);
            let (length, width) = class.footprint_m();
            let point = vibe_shared::TrajectoryPoint {
                track_id: t.id,
                frame_id: t.frame,
                timestamp_ms: (t.frame as f64 * 1000.0 / fps).round() as i64,
                agent_type: class,
                x: g[i].x,
                y: g[i].y,
                vx,
                vy,
                psi_rad: psi,
                length,
                width,
            };
            out.push((point, *t));
        }
    }
    out
}

/// Drops exact repeats of a detection row (same frame, id, box, score and columns 8–10: a file
/// concatenated twice, a writer that flushed twice), which would otherwise become two tracks of
/// one object; keeps the first of each and the file order. Returns how many were dropped.
pub fn drop_repeated_rows(rows: &mut Vec<MotRow>) -> usize {
    let key = |r: &MotRow| {
        let b = &r.bbox;
        let [c8, c9, c10] = r.extra;
        (r.frame, r.id, [b.x, b.y, b.w, b.h, r.score, c8, c9, c10].map(f64::to_bits))
    };
    let before = rows.len();
    let mut seen = std::collections::HashSet::with_capacity(rows.len());
    rows.retain(|r| seen.insert(key(r)));
    before - rows.len()
}

/// The detections of MOTChallenge rows, ordered by frame (stable: a frame keeps its file order).
pub fn detections_by_frame(rows: &[MotRow]) -> Vec<Detection> {
    let mut dets: Vec<Detection> = rows.iter().map(MotRow::to_detection).collect();
    dets.sort_by_key(|d| d.frame);
    dets
}

/// Feed `detections` (ordered by frame, as [`detections_by_frame`] gives them) through
/// `tracker`, every frame from 1 to the last, calling `progress(frame, last)` after each.
/// Returns every reported row, ordered by frame then id.
pub fn run_sequence(
    tracker: &mut impl FrameTracker,
    detections: &[Detection],
    progress: impl FnMut(u32, u32),
) -> Vec<Track> {
    run_sequence_moving(tracker, detections, &[], progress)
}

/// As [`run_sequence`], with the camera's motion: `motion[f]` (when there is one) is how the
/// image moved from frame `f − 1` to frame `f`, handed to [`FrameTracker::compensate`] before
/// frame `f`'s update.
pub fn run_sequence_moving(
    tracker: &mut impl FrameTracker,
    detections: &[Detection],
    motion: &[Option<ImageMotion>],
    mut progress: impl FnMut(u32, u32),
) -> Vec<Track> {
    let mut out = Vec::with_capacity(detections.len());
    let done: anyhow::Result<()> = each_frame(detections, |frame, dets, last| {
        if let Some(Some(m)) = motion.get(frame as usize) {
            tracker.compensate(m);
        }
        out.extend_from_slice(tracker.update(frame, dets));
        progress(frame, last);
        Ok(tracker.idle())
    });
    debug_assert!(done.is_ok(), "the step cannot fail");
    sort_rows(&mut out);
    out
}

/// Call `step(frame, its detections, last frame)` for every frame from 1 to the last one of
/// `detections` (ordered by frame), empty frames included, except that when `step` answers
/// `true` (the tracker is idle: an empty frame changes nothing) the empty frames up to the next
/// detection are passed over; stops at the first error. Frame 0 does not exist (MOTChallenge
/// frames are 1-based): such rows are skipped.
fn each_frame(
    detections: &[Detection],
    mut step: impl FnMut(u32, &[Detection], u32) -> anyhow::Result<bool>,
) -> anyhow::Result<()> {
    let last = detections.iter().map(|d| d.frame).max().unwrap_or(0);
    let mut start = 0;
    let mut frame = 1u32;
    while frame <= last {
        start += detections[start..].iter().take_while(|d| d.frame < frame).count();
        let len = detections[start..].iter().take_while(|d| d.frame == frame).count();
        let idle = step(frame, &detections[start..start + len], last)?;
        start += len;
        frame = match detections.get(start) {
            Some(next) if idle => next.frame.max(frame.saturating_add(1)),
            _ if frame == u32::MAX => break,
            _ => frame + 1,
        };
    }
    Ok(())
}

/// Appearance features for a frame's detections, frame after frame (an embedder reading the
/// video in step, or features computed beforehand).
pub trait FeatureSource {
    /// The features of `detections` of MOT frame `frame` (1-based, called in increasing
    /// order, possibly skipping frames): the tracker's `feature_dim` numbers per detection.
    fn features(&mut self, frame: u32, detections: &[Detection]) -> anyhow::Result<&[f32]>;
}

/// Features computed beforehand: `frames[f − 1]` holds frame `f`'s, row after row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PrecomputedFeatures {
    /// One vector per frame.
    pub frames: Vec<Vec<f32>>,
}

impl FeatureSource for PrecomputedFeatures {
    fn features(&mut self, frame: u32, _detections: &[Detection]) -> anyhow::Result<&[f32]> {
        let i = (frame as usize).checked_sub(1);
        Ok(i.and_then(|i| self.frames.get(i)).map_or(&[], Vec::as_slice))
    }
}

/// [`run_sequence`] for a tracker that takes appearance features: each frame's detections go
/// through `features` and then, with their features, through `tracker`. Stops at the first error
/// of the feature source (a video that ends early, say).
pub fn run_sequence_with_features(
    tracker: &mut impl FeatureTracker,
    detections: &[Detection],
    features: &mut impl FeatureSource,
    progress: impl FnMut(u32, u32),
) -> anyhow::Result<Vec<Track>> {
    run_sequence_with_features_moving(tracker, detections, features, &[], progress)
}

/// As [`run_sequence_with_features`], with the camera's motion per frame (as
/// [`run_sequence_moving`] takes it).
pub fn run_sequence_with_features_moving(
    tracker: &mut impl FeatureTracker,
    detections: &[Detection],
    features: &mut impl FeatureSource,
    motion: &[Option<ImageMotion>],
    mut progress: impl FnMut(u32, u32),
) -> anyhow::Result<Vec<Track>> {
    let mut out = Vec::with_capacity(detections.len());
    each_frame(detections, |frame, dets, last| {
        if let Some(Some(m)) = motion.get(frame as usize) {
            tracker.compensate(m);
        }
        let f = if dets.is_empty() { &[][..] } else { features.features(frame, dets)? };
        out.extend_from_slice(tracker.update_with_features(frame, dets, f));
        progress(frame, last);
        Ok(tracker.idle())
    })?;
    sort_rows(&mut out);
    Ok(out)
}

/// What a run with appearance gave.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureRun {
    /// The rows, ordered by frame then id (interpolated when the options say so).
    pub tracks: Vec<Track>,
    /// Matches made by each stage: appearance, IOU, nearest neighbour (Deep SORT: its
    /// appearance cascade, its IOU step, 0).
    pub stage_counts: [u64; 3],
}

/// [`track_detections`] for the ViBe tracker (in the space of `projector`) or Deep SORT (image
/// space) with appearance: `features` gives `feature_dim` numbers per detection (set
/// `options.vibe.feature_dim` to the embedder's length).
pub fn track_detections_with_features<P: Projector>(
    detections: &[Detection],
    options: &RunOptions,
    projector: P,
    features: &mut impl FeatureSource,
    progress: impl FnMut(u32, u32),
) -> anyhow::Result<FeatureRun> {
    track_detections_with_features_moving(detections, options, projector, features, &[], progress)
}

/// As [`track_detections_with_features`], with the camera's motion per frame (the ViBe tracker
/// in image space compensates it; Deep SORT, as published, does not).
pub fn track_detections_with_features_moving<P: Projector>(
    detections: &[Detection],
    options: &RunOptions,
    projector: P,
    features: &mut impl FeatureSource,
    motion: &[Option<ImageMotion>],
    progress: impl FnMut(u32, u32),
) -> anyhow::Result<FeatureRun> {
    if options.vibe.feature_dim == 0 {
        anyhow::bail!("feature_dim is 0: set it to the embedder's embedding length");
    }
    let (mut tracks, stage_counts) = match options.kind {
        TrackerKind::ViBe => {
            let mut tracker = ViBeTracker::new(options.vibe, projector);
            let tracks = run_sequence_with_features_moving(&mut tracker, detections, features, motion, progress)?;
            (tracks, tracker.stage_counts())
        }
        TrackerKind::DeepSort => {
            let mut tracker = DeepSortTracker::new(deep_sort_config(options));
            let tracks = run_sequence_with_features_moving(&mut tracker, detections, features, motion, progress)?;
            let [a, b] = tracker.match_counts();
            (tracks, [a, b, 0])
        }
        TrackerKind::Sort | TrackerKind::Iou | TrackerKind::ByteTrack | TrackerKind::OcSort => {
            anyhow::bail!(
                "appearance features need the ViBe tracker or Deep SORT (SORT, ByteTrack, OC-SORT and the IOU tracker take none)"
            )
        }
    };
    interpolate(&mut tracks, options.interpolate_frames());
    Ok(FeatureRun { tracks, stage_counts })
}

/// Fill each track's gaps of at most `max_gap` missing frames with boxes interpolated linearly
/// between the rows on either side (offline post-processing). Rows come back ordered by frame
/// then id.
pub fn interpolate(rows: &mut Vec<Track>, max_gap: u32) {
    if max_gap == 0 {
        return;
    }
    rows.sort_by_key(|t| (t.id, t.frame));
    let mut filled = Vec::new();
    for pair in rows.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        let gap = b.frame.saturating_sub(a.frame);
        if a.id != b.id || gap < 2 || gap - 1 > max_gap {
            continue;
        }
        for frame in a.frame + 1..b.frame {
            let s = f64::from(frame - a.frame) / f64::from(gap);
            let lerp = |x: f64, y: f64| x + s * (y - x);
            let bbox = BBox::new(
                lerp(a.bbox.x, b.bbox.x),
                lerp(a.bbox.y, b.bbox.y),
                lerp(a.bbox.w, b.bbox.w),
                lerp(a.bbox.h, b.bbox.h),
            );
            let ground = a.ground.zip(b.ground).map(|(p, q)| GroundPoint::new(lerp(p.x, q.x), lerp(p.y, q.y)));
            // the larger of the two ends' σ: a lower bound (the straight line adds its own error)
            let sigma_m = a.sigma_m.zip(b.sigma_m).map(|(p, q)| p.max(q));
            filled.push(Track {
                frame,
                bbox,
                ground,
                velocity: a.velocity.and(b.velocity),
                sigma_m,
                observed: false,
                ..*a
            });
        }
    }
    rows.extend(filled);
    sort_rows(rows);
}

/// A deterministic synthetic crowd for tests and benchmarks: `n` objects crossing a 1000 × 500
/// image at their own speeds (wrapping round, which makes new identities), each missed in about
/// one frame out of eight. Frame `f` (1-based) is element `f − 1`.
pub fn synthetic_crowd(frames: u32, n: usize, seed: u64) -> Vec<Vec<Detection>> {
    let mut state = seed;
    let mut rand = move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 33) as f64 / (1u64 << 31) as f64
    };
    let objects: Vec<[f64; 4]> =
        (0..n).map(|_| [rand() * 1000.0, rand() * 500.0, rand() * 6.0 - 3.0, 30.0 + rand() * 60.0]).collect();
    (1..=frames)
        .map(|frame| {
            let mut dets = Vec::with_capacity(n);
            for &[x0, y, vx, h] in &objects {
                let (seen, score) = (rand() > 0.125, 0.5 + 0.5 * rand());
                if seen {
                    let x = (x0 + vx * f64::from(frame)).rem_euclid(1000.0);
                    dets.push(Detection { frame, bbox: BBox::new(x, y, 0.4 * h, h), score, class: None, ground: None });
                }
            }
            dets
        })
        .collect()
}

/// Detections (ordered by frame) split into one vector per frame, frames 1 to the last.
pub fn split_by_frame(detections: &[Detection]) -> Vec<Vec<Detection>> {
    let last = detections.iter().map(|d| d.frame).max().unwrap_or(0);
    let mut frames = vec![Vec::new(); last as usize];
    for d in detections {
        if let Some(f) = (d.frame as usize).checked_sub(1).and_then(|i| frames.get_mut(i)) {
            f.push(*d);
        }
    }
    frames
}

/// Order rows by frame, then id.
fn sort_rows(rows: &mut [Track]) {
    rows.sort_by_key(|t| (t.frame, t.id));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(id: u32, frame: u32, x: f64) -> Track {
        Track::in_image(id, frame, None, BBox::new(x, 0.0, 10.0, 20.0))
    }

    #[test]
    fn interpolates_short_gaps_only() {
        let mut rows = vec![row(1, 1, 0.0), row(1, 4, 30.0), row(1, 10, 0.0), row(2, 2, 5.0)];
        interpolate(&mut rows, 2);
        let got: Vec<_> = rows.iter().map(|t| (t.id, t.frame, t.bbox.x)).collect();
        assert_eq!(got, [(1, 1, 0.0), (1, 2, 10.0), (2, 2, 5.0), (1, 3, 20.0), (1, 4, 30.0), (1, 10, 0.0)]);
    }

    #[test]
    fn runs_every_frame_even_empty_ones() {
        struct Count(Vec<(u32, usize)>);
        impl FrameTracker for Count {
            fn update(&mut self, frame: u32, d: &[Detection]) -> &[Track] {
                self.0.push((frame, d.len()));
                &[]
            }
        }
        let det =
            |frame| Detection { frame, bbox: BBox::new(0.0, 0.0, 1.0, 1.0), score: 1.0, class: None, ground: None };
        let mut c = Count(Vec::new());
        let mut calls = 0;
        run_sequence(&mut c, &[det(1), det(1), det(3)], |_, last| {
            calls += 1;
            assert_eq!(last, 3);
        });
        assert_eq!(c.0, [(1, 2), (2, 0), (3, 1)]);
        assert_eq!(calls, 3);
    }

    #[test]
    fn features_reach_the_tracker_frame_by_frame() {
        struct Seen(Vec<(u32, usize, Vec<f32>)>);
        impl FeatureTracker for Seen {
            fn update_with_features(&mut self, frame: u32, d: &[Detection], f: &[f32]) -> &[Track] {
                self.0.push((frame, d.len(), f.to_vec()));
                &[]
            }
            fn feature_dim(&self) -> usize {
                1
            }
        }
        let det =
            |frame| Detection { frame, bbox: BBox::new(0.0, 0.0, 1.0, 1.0), score: 1.0, class: None, ground: None };
        let mut features = PrecomputedFeatures { frames: vec![vec![1.0, 2.0], vec![], vec![3.0]] };
        let mut t = Seen(Vec::new());
        run_sequence_with_features(&mut t, &[det(1), det(1), det(3)], &mut features, |_, _| {}).unwrap();
        assert_eq!(t.0, [(1, 2, vec![1.0, 2.0]), (2, 0, vec![]), (3, 1, vec![3.0])]);
        // an error of the source stops the run
        struct Failing;
        impl FeatureSource for Failing {
            fn features(&mut self, frame: u32, _: &[Detection]) -> anyhow::Result<&[f32]> {
                anyhow::bail!("video ended before frame {frame}")
            }
        }
        let e = run_sequence_with_features(&mut Seen(Vec::new()), &[det(2)], &mut Failing, |_, _| {}).unwrap_err();
        assert_eq!(e.to_string(), "video ended before frame 2");
    }
}
