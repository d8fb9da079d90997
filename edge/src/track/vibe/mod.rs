//! The ViBe tracker, as the paper's appendix describes it, over one [`Projector`] so that the
//! same logic tracks in image pixels or on the ground plane in metres.
//!
//! Per frame: every track's Kalman filter predicts; then three association stages, each over
//! what the stages before it left unmatched —
//! 1. appearance (only when the detections carry features): the minimum cosine distance between
//!    the detection's feature and the track's stored ones, gated by a radius around the
//!    prediction, by the Mahalanobis distance to it (as Deep SORT gates its appearance cascade)
//!    and by a cosine threshold; Hungarian;
//! 2. IOU against each track's last matched box, moved to where the Kalman prediction is seen in
//!    the image, for the tracks matched in the previous frame (gated by appearance when there are
//!    features); Hungarian;
//! 3. nearest neighbour, confirmed tracks only, by Mahalanobis distance to the prediction, gated
//!    at the 95% χ² quantile and by a radius that shrinks with the time the track has been lost.
//!
//! Then the lifecycle: an unmatched detection starts a tentative track; a track is confirmed once
//! its matches have overlapped its previous box (IoU ≥ `min_iou`) more than `confirm_s` seconds
//! of frames in a row; a tentative track that misses a frame is deleted; a confirmed one is lost
//! while it misses and deleted after `max_lost_s` seconds of frames (lifetimes are seconds,
//! converted with the sequence's frame rate). Only confirmed tracks are reported. A track never
//! takes a detection of another class.
//!
//! Every gate and noise is measured in object heights (the box height in image space, the
//! class's height in metres on the ground), so one parameter set serves both spaces.

use super::assign::{Assigner, CostMatrix};
use super::cmc::ImageMotion;
use super::gallery::{frame_features, mark, Gallery, Ring};
use super::kalman::{AxisNoise, ConstantVelocity};
use super::ocsort::{agreement, direction, Trail};
mod space;
use super::{remember, FrameTracker, History};
pub use space::{GroundPlane, ImageSpace, Located, Projector};
use vibe_shared::{BBox, Detection, GroundPoint, RoadUserClass, Track};

/// Every threshold of the ViBe tracker, with its default and where the default comes from.
///
/// Lifetimes are in seconds and become frame counts through `frame_rate` (the sequence's rate:
/// a track that may coast 1 s coasts 7 frames at PETS09's 7 fps and 25 at TUD's 25 fps), so one
/// parameter set serves videos of any rate ([`confirm_after`](Self::confirm_after),
/// [`max_missed`](Self::max_missed)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViBeConfig {
    /// A track is confirmed after more consecutive overlapping matches than this many seconds
    /// hold frames (default 1/3 s: the paper's "more than five consecutive IOU associations" at
    /// the edge's 15 Hz).
    pub confirm_s: f64,
    /// Seconds a confirmed track may miss before it is deleted (default 4 s; chosen by leave one
    /// sequence out on MOT15, see BENCHMARKS.md "Tracker on unseen footage").
    pub max_lost_s: f64,
    /// Minimum IoU of a stage 2 match and of an overlap that counts towards confirmation
    /// (default 0.3: SORT's threshold).
    pub min_iou: f64,
    /// Maximum cosine distance of a stage 1 (appearance) match, and stage 2's appearance gate
    /// (default 0.2: DeepSORT's; a trained model carries its own, its distance at 1 % false
    /// matches on held-out pairs).
    pub max_cosine: f32,
    /// Stage 1 gate: maximum distance of a detection from the track's prediction, in object
    /// heights (default 1.0).
    pub appearance_radius: f64,
    /// Stage 1 gate on the squared Mahalanobis distance to the prediction, as Deep SORT gates its
    /// appearance cascade (default 5.991: the 95% quantile of χ² with 2 degrees of freedom;
    /// infinity leaves only the radius).
    pub appearance_gate: f64,
    /// Stage 3 gate on the squared Mahalanobis distance to the prediction (default 5.991: the
    /// 95% quantile of χ² with 2 degrees of freedom).
    pub nn_gate: f64,
    /// Stage 3's second gate, a radius around the prediction in object heights that *shrinks*
    /// with the time the track has been lost, linearly from `nn_radius` (lost one frame) to
    /// `nn_radius / max_missed()` (its last frame before deletion) (default
    /// 1.0, stage 1's radius). The Mahalanobis gate alone grows as a lost track's covariance
    /// grows, handing a long-lost track to whoever walks into its predicted spot; infinity turns
    /// the radius off.
    pub nn_radius: f64,
    /// ByteTrack's second association: a detection scoring below this only continues a track —
    /// after the three stages, the confirmed tracks matched in the last frame and left unmatched
    /// take such detections by IoU ≥ `low_iou` (Hungarian), and a low detection left over starts
    /// no track (default 0.6, ByteTrack's `track_thresh`, chosen over 0 — the stage off — by the
    /// leave-one-out protocol, BENCHMARKS.md "Tracker on unseen footage"; the edge's detector
    /// keeps boxes from its own confidence threshold up, so a lower detector threshold feeds it).
    pub low_score: f64,
    /// Minimum IoU of a low-score match (default 0.5: ByteTrack's second association).
    pub low_iou: f64,
    /// Process noise of the position per frame, standard deviation in object heights (default
    /// 1/20: DeepSORT's).
    pub std_position: f64,
    /// Process noise of the velocity per frame, standard deviation in object heights per frame
    /// (default 1/160: DeepSORT's).
    pub std_velocity: f64,
    /// Measurement noise of a detection's position, standard deviation in object heights
    /// (default 1/20: DeepSORT's).
    pub std_measurement: f64,
    /// Length of an appearance feature; 0 when detections carry none (default 0).
    pub feature_dim: usize,
    /// Features stored per track, the most recent kept (default 100: DeepSORT's budget).
    pub feature_budget: usize,
    /// Report a track's rows from before its confirmation when it is confirmed (default true;
    /// those rows are up to `confirm_after() + 1` frames late; false reports strictly online).
    pub backfill: bool,
    /// Input frame rate (frames per second): converts the lifetimes to frames and reports
    /// ground-plane velocities in m/s (default 15 Hz: the edge's).
    pub frame_rate: f64,
    /// Tracks and detections per frame the buffers are sized for (more grows them once;
    /// default 64).
    pub capacity: usize,
    /// OC-SORT's observation-centric re-update: a track matched again after missing frames
    /// has its filter rolled back to its last observation and re-run over the gap along a
    /// straight line to the new one (one virtual observation per frame), instead of one update
    /// after the coasted prediction, so the velocity it coasted on does not survive the gap.
    pub reupdate: bool,
    /// OC-SORT's observation-centric momentum in stage 2: the IoU cost is lowered by this
    /// weight × the detection's score × how well the direction from the track's observation
    /// [`MOMENTUM_FRAMES`] frames back to the detection agrees with its observed direction of
    /// motion ((π/2 − angle) / π, in ±½); 0: off (OC-SORT's inertia is 0.2).
    pub momentum: f64,
    /// Boxes cut by the image border ([`Located::clipped`]: a car driving into or out of the
    /// frame) place the object where its visible part is — ahead of it as it enters, behind it
    /// as it leaves — which made every tracked car on the built-in scene enter 1.9 m ahead of
    /// itself at half its speed, and prepare drop half the tracks for their acceleration. With
    /// this on (the default; ground plane only): a track born on a clipped box restarts its
    /// filter at its first whole box and holds its rows until that box has settled (as long as
    /// a confirmation takes), then reports the clipped ones on the line through the first whole
    /// box and the latest; a clipped box after that reports the position dead-reckoned from the
    /// last whole one (a track never whole, from where it was born, at rest); both reach at
    /// most [`CLIPPED_REACH_M`], farther rows have no ground point. Image boxes and identities
    /// are as without it.
    pub border: bool,
}

/// How far (metres, about a car's length and a half) a clipped box's position is carried along
/// the track's line from its nearest whole box ([`ViBeConfig::border`]); farther, the row has no
/// ground point. (A car standing cut by the border keeps its place however long it stands.)
pub const CLIPPED_REACH_M: f64 = 6.0;

/// How far back (frames) the momentum's direction is taken from (OC-SORT's `delta_t`).
pub const MOMENTUM_FRAMES: u32 = 3;

impl Default for ViBeConfig {
    fn default() -> Self {
        Self {
            confirm_s: 1.0 / 3.0,
            max_lost_s: 4.0,
            min_iou: 0.3,
            max_cosine: 0.2,
            appearance_radius: 1.0,
            appearance_gate: 5.991,
            nn_gate: 5.991,
            nn_radius: 1.0,
            low_score: 0.6,
            low_iou: 0.5,
            std_position: 1.0 / 20.0,
            std_velocity: 1.0 / 160.0,
            std_measurement: 1.0 / 20.0,
            feature_dim: 0,
            feature_budget: 100,
            backfill: true,
            frame_rate: 15.0,
            capacity: 64,
            reupdate: false,
            momentum: 0.0,
            border: true,
        }
    }
}

impl ViBeConfig {
    /// The frame rate the lifetimes are converted with (15 Hz when `frame_rate` is not a
    /// positive finite number).
    pub fn rate(&self) -> f64 {
        if self.frame_rate.is_finite() && self.frame_rate > 0.0 {
            self.frame_rate
        } else {
            15.0
        }
    }

    /// `seconds` as a whole number of frames at [`rate`](Self::rate) (rounded; 0 for a
    /// non-positive or non-finite time, saturating at `u32::MAX`).
    pub fn frames(&self, seconds: f64) -> u32 {
        let f = (seconds * self.rate()).round();
        if f.is_finite() && f > 0.0 {
            f.min(f64::from(u32::MAX)) as u32
        } else if f == f64::INFINITY {
            u32::MAX
        } else {
            0
        }
    }

    /// Consecutive overlapping matches a track must exceed to be confirmed (`confirm_s` in
    /// frames, at least 1).
    pub fn confirm_after(&self) -> u32 {
        self.frames(self.confirm_s).max(1)
    }

    /// Frames a confirmed track may miss before it is deleted (`max_lost_s` in frames).
    pub fn max_missed(&self) -> u32 {
        self.frames(self.max_lost_s)
    }

    /// With `max_missed` frames of coasting instead of `max_lost_s` (tests and callers that
    /// think in frames at this rate).
    pub fn with_max_missed(self, frames: u32) -> Self {
        Self { max_lost_s: f64::from(frames) / self.rate(), ..self }
    }

    /// Stage 3's radius (object heights) for a track lost `lost` frames: the full radius for
    /// a track matched in the last frame or lost one frame, down to `1 / max_missed` of it in a
    /// track's last frame before deletion.
    fn nn_radius_after(&self, lost: u32) -> f64 {
        let max = self.max_missed().max(1);
        let lost = lost.clamp(1, max);
        self.nn_radius * f64::from(max + 1 - lost) / f64::from(max)
    }
}

/// Where a track is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// New; not reported until confirmed.
    Tentative,
    /// Matched in the last frame and reported.
    Confirmed,
    /// Confirmed, but missed the last `n` frames (not reported while lost).
    Lost(u32),
}

/// What happened to a track in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Event {
    /// Matched; `streak` consecutive overlapping matches so far.
    Matched { streak: u32 },
    /// No detection this frame.
    Missed,
}

/// The lifecycle: the next phase, or `None` when the track is deleted.
fn next_phase(phase: Phase, event: Event, c: &ViBeConfig) -> Option<Phase> {
    match (phase, event) {
        (Phase::Tentative, Event::Matched { streak }) if streak > c.confirm_after() => Some(Phase::Confirmed),
        (Phase::Tentative, Event::Matched { .. }) => Some(Phase::Tentative),
        (Phase::Tentative, Event::Missed) => None,
        (Phase::Confirmed | Phase::Lost(_), Event::Matched { .. }) => Some(Phase::Confirmed),
        (Phase::Confirmed, Event::Missed) => (c.max_missed() >= 1).then_some(Phase::Lost(1)),
        (Phase::Lost(n), Event::Missed) => (n < c.max_missed()).then_some(Phase::Lost(n + 1)),
    }
}

/// Which stage matched a track.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    Appearance = 0,
    Iou = 1,
    Nearest = 2,
}

/// One track.
#[derive(Debug, Clone)]
struct ViBeTrack {
    id: u32,
    class: Option<RoadUserClass>,
    phase: Phase,
    /// Set when the lifecycle deletes the track; removed at the end of the frame.
    deleted: bool,
    kf: ConstantVelocity<2>,
    /// The filter just after its last observation (the re-update's starting point).
    at_last: ConstantVelocity<2>,
    /// Its observed positions (the re-update's line, the momentum's look-back).
    trail: Trail<[f64; 2]>,
    /// Its observed direction of motion (unit vector), if known.
    direction: Option<[f64; 2]>,
    /// Object height (tracking units) of the last match: the scale of this track's noise.
    unit: f64,
    last_box: BBox,
    streak: u32,
    /// Its features in the gallery.
    ring: Ring,
    history: History,
    /// The frame, position and velocity (per frame) of its last whole box: a clipped box's row
    /// continues from there at that velocity.
    last_whole: (u32, [f64; 2], [f64; 2]),
    /// The frame and position of its first box the image border did not cut (see
    /// [`ViBeConfig::border`]); `None` while it has had none.
    whole_from: Option<(u32, [f64; 2])>,
}

/// The ViBe tracker over a [`Projector`].
#[derive(Debug, Clone)]
pub struct ViBeTracker<P> {
    config: ViBeConfig,
    projector: P,
    tracks: Vec<ViBeTrack>,
    next_id: u32,
    // per-frame buffers, sized once
    located: Vec<Option<Located>>,
    det_free: Vec<bool>,
    /// Detections below `low_score`, not yet taken (BYTE's second association).
    det_low: Vec<bool>,
    assigned: Vec<Option<(usize, Stage)>>,
    rows: Vec<usize>,
    cols: Vec<usize>,
    /// Stage 2: each row's last box, placed at its prediction.
    expected: Vec<BBox>,
    cost: CostMatrix,
    assigner: Assigner,
    gallery: Gallery,
    stage_counts: [u64; 3],
    out: Vec<Track>,
}

impl<P: Projector> ViBeTracker<P> {
    /// A tracker with `config` in the space of `projector`.
    pub fn new(config: ViBeConfig, projector: P) -> Self {
        let n = config.capacity.max(1);
        Self {
            config,
            projector,
            tracks: Vec::with_capacity(2 * n),
            next_id: 1,
            located: Vec::with_capacity(n),
            det_free: Vec::with_capacity(n),
            det_low: Vec::with_capacity(n),
            assigned: Vec::with_capacity(2 * n),
            rows: Vec::with_capacity(2 * n),
            cols: Vec::with_capacity(n),
            expected: Vec::with_capacity(2 * n),
            cost: CostMatrix::with_capacity(2 * n, n),
            assigner: Assigner::with_capacity(2 * n),
            gallery: Gallery::new(config.feature_dim, config.feature_budget, 2 * n),
            stage_counts: [0; 3],
            out: Vec::with_capacity(n * (config.confirm_after().min(super::HISTORY as u32) as usize + 2)),
        }
    }

    /// How many matches each stage made so far: appearance, IOU, nearest neighbour.
    pub fn stage_counts(&self) -> [u64; 3] {
        self.stage_counts
    }

    /// The configuration.
    pub fn config(&self) -> &ViBeConfig {
        &self.config
    }

    /// Track one frame whose detections carry appearance features: `features` holds
    /// `feature_dim` numbers per detection, row after row. Features of another length (or
    /// none) make this frame skip stage 1 and the appearance gates.
    pub fn update_with_features(&mut self, frame: u32, detections: &[Detection], features: &[f32]) -> &[Track] {
        self.step(frame, detections, frame_features(features, self.config.feature_dim, detections.len()))
    }

    fn step(&mut self, frame: u32, detections: &[Detection], features: &[f32]) -> &[Track] {
        let c = self.config;
        self.out.clear();
        self.located.clear();
        self.located.extend(detections.iter().map(|d| self.projector.locate(d)));
        self.det_free.clear();
        // a NaN score counts as high (the file's fault, not a reason to lose the detection)
        let low = |d: &Detection| d.score < c.low_score;
        self.det_free.extend(self.located.iter().zip(detections).map(|(l, d)| l.is_some() && !low(d)));
        self.det_low.clear();
        self.det_low.extend(self.located.iter().zip(detections).map(|(l, d)| l.is_some() && low(d)));
        for t in &mut self.tracks {
            t.kf.predict(&noise(&c, t.unit));
            t.trail.predicted();
        }
        self.assigned.clear();
        self.assigned.resize(self.tracks.len(), None);
        let with_features = !features.is_empty();
        if with_features {
            self.gallery.set_frame(features);
        }

        // stage 1: appearance, gated by a radius around the prediction and by the Mahalanobis distance
        if with_features {
            self.select(|_| true);
            let (tracks, located, dets, rows, cols) = (&self.tracks, &self.located, detections, &self.rows, &self.cols);
            let gallery = &self.gallery;
            self.cost.fill(rows.len(), cols.len(), |r, k| {
                let (t, d) = (&tracks[rows[r]], cols[k]);
                let Some(l) = located[d] else { return f64::INFINITY };
                let p = t.kf.position();
                let far = (p[0] - l.position[0]).hypot(p[1] - l.position[1]) > c.appearance_radius * t.unit
                    || t.kf.mahalanobis_sq(&l.position, &noise(&c, t.unit)) > c.appearance_gate;
                if t.class != dets[d].class || far {
                    return f64::INFINITY;
                }
                match gallery.distance(&t.ring, features, d) {
                    Some(cos) if cos <= c.max_cosine => f64::from(cos),
                    _ => f64::INFINITY,
                }
            });
            let pairs = self.assigner.hungarian(&self.cost, f64::INFINITY);
            mark(pairs, &self.rows, &self.cols, &mut self.assigned, &mut self.det_free, |d| (d, Stage::Appearance));
        }

        // stage 2: IOU against the last matched box, for the tracks matched in the last frame
        // (DeepSORT's rule: a lost track's box says little), gated by appearance
        self.select(|t| !matches!(t.phase, Phase::Lost(_)));
        self.place_rows();
        {
            let (tracks, dets, rows, cols, expected, located) =
                (&self.tracks, detections, &self.rows, &self.cols, &self.expected, &self.located);
            let gallery = &self.gallery;
            self.cost.fill(rows.len(), cols.len(), |r, k| {
                let (t, d) = (&tracks[rows[r]], cols[k]);
                let iou = expected[r].iou(&dets[d].bbox);
                if t.class != dets[d].class || iou < c.min_iou {
                    return f64::INFINITY;
                }
                // a veto needs both features: a detection without one is judged by overlap alone
                if with_features && gallery.distance(&t.ring, features, d).is_some_and(|cos| cos > c.max_cosine) {
                    return f64::INFINITY;
                }
                let momentum = match (c.momentum > 0.0, t.direction, located[d]) {
                    (true, Some(v), Some(l)) => {
                        direction(t.trail.previous(MOMENTUM_FRAMES), l.position).map_or(0.0, |w| {
                            let score = if dets[d].score.is_finite() { dets[d].score.clamp(0.0, 1.0) } else { 1.0 };
                            c.momentum * score * agreement(v, w)
                        })
                    }
                    _ => 0.0,
                };
                // shifted by the largest bonus so that no cost is negative
                1.0 - iou - momentum + 0.5 * c.momentum.max(0.0)
            });
        }
        let pairs = self.assigner.hungarian(&self.cost, f64::INFINITY);
        mark(pairs, &self.rows, &self.cols, &mut self.assigned, &mut self.det_free, |d| (d, Stage::Iou));

        // stage 3: nearest neighbour for confirmed tracks, by Mahalanobis distance
        self.select(|t| t.phase != Phase::Tentative);
        {
            let (tracks, located, dets, rows, cols) = (&self.tracks, &self.located, detections, &self.rows, &self.cols);
            self.cost.fill(rows.len(), cols.len(), |r, k| {
                let (t, d) = (&tracks[rows[r]], cols[k]);
                let Some(l) = located[d] else { return f64::INFINITY };
                if t.class != dets[d].class {
                    return f64::INFINITY;
                }
                let m = t.kf.mahalanobis_sq(&l.position, &noise(&c, t.unit));
                let lost = if let Phase::Lost(n) = t.phase { n } else { 0 };
                let p = t.kf.position();
                let near = (p[0] - l.position[0]).hypot(p[1] - l.position[1]) <= c.nn_radius_after(lost) * t.unit;
                if m <= c.nn_gate && near {
                    m
                } else {
                    f64::INFINITY
                }
            });
        }
        let pairs = self.assigner.greedy(&self.cost, f64::INFINITY);
        mark(pairs, &self.rows, &self.cols, &mut self.assigned, &mut self.det_free, |d| (d, Stage::Nearest));

        // BYTE: confirmed tracks matched in the last frame and still free take low-score
        // detections by overlap with where they are expected (counted as IOU matches)
        if self.det_low.iter().any(|&l| l) {
            self.rows.clear();
            for (i, t) in self.tracks.iter().enumerate() {
                if self.assigned[i].is_none() && t.phase == Phase::Confirmed {
                    self.rows.push(i);
                }
            }
            self.cols.clear();
            self.cols.extend(self.det_low.iter().enumerate().filter(|(_, &f)| f).map(|(d, _)| d));
            self.place_rows();
            let (tracks, dets, rows, cols, expected) =
                (&self.tracks, detections, &self.rows, &self.cols, &self.expected);
            self.cost.fill(rows.len(), cols.len(), |r, k| {
                let (t, d) = (&tracks[rows[r]], cols[k]);
                let iou = expected[r].iou(&dets[d].bbox);
                if t.class != dets[d].class || iou.is_nan() || iou < c.low_iou {
                    f64::INFINITY
                } else {
                    1.0 - iou
                }
            });
            let pairs = self.assigner.hungarian(&self.cost, f64::INFINITY);
            mark(pairs, &self.rows, &self.cols, &mut self.assigned, &mut self.det_low, |d| (d, Stage::Iou));
        }

        // lifecycle
        for i in 0..self.tracks.len() {
            match self.assigned[i] {
                Some((d, stage)) => {
                    self.stage_counts[stage as usize] += 1;
                    self.apply_match(i, frame, &detections[d], d, features)
                }
                None => {
                    let t = &mut self.tracks[i];
                    match next_phase(t.phase, Event::Missed, &c) {
                        Some(p) => t.phase = p,
                        None => {
                            // a confirmed track still holding rows reports them as it goes
                            if t.phase != Phase::Tentative && !t.history.is_empty() {
                                self.release(i, c.backfill, frame, None);
                            }
                            self.tracks[i].deleted = true;
                        }
                    }
                }
            }
        }
        self.remove_deleted();
        for (d, det) in detections.iter().enumerate() {
            if self.det_free[d] {
                self.birth(frame, det, d, features);
            }
        }
        &self.out
    }

    /// A frame that was never observed (dropped before it reached the tracker): every filter
    /// predicts one step and confirmed or lost tracks count a miss, so `max_missed` keeps real
    /// time; a tentative track is kept as it is (nothing seen contradicts it, and an empty
    /// [`FrameTracker::update`] would delete it). Reports nothing.
    pub fn skip_frame(&mut self, _frame: u32) {
        let c = self.config;
        for t in &mut self.tracks {
            t.kf.predict(&noise(&c, t.unit));
            t.trail.predicted();
            if t.phase != Phase::Tentative {
                match next_phase(t.phase, Event::Missed, &c) {
                    Some(p) => t.phase = p,
                    None => t.deleted = true,
                }
            }
        }
        self.remove_deleted();
    }

    /// The image moved by `motion` since the last frame: in image space every track's filter
    /// (and its state at its last observation), last box and scale move with it. On the ground
    /// plane nothing moves (a moving camera there needs a new calibration, not this).
    pub fn compensate(&mut self, motion: &ImageMotion) {
        if self.projector.on_ground() || !motion.is_plausible() {
            return;
        }
        let s = motion.scale();
        for t in &mut self.tracks {
            t.kf.transform(motion.a, motion.t);
            t.at_last.transform(motion.a, motion.t);
            t.trail.map(|p| motion.apply(p));
            t.direction = t.direction.and_then(|v| {
                let w = motion.apply_vector(v);
                let len = w[0].hypot(w[1]);
                (len > 1e-12).then(|| [w[0] / len, w[1] / len])
            });
            t.last_box = motion.apply_box(&t.last_box);
            t.unit *= s;
        }
    }

    /// Fill `expected` with where each track of `rows` is expected in the image: its last box
    /// moved to its prediction (stage 2 and BYTE compare detections with these).
    fn place_rows(&mut self) {
        self.expected.clear();
        for &i in &self.rows {
            let t = &self.tracks[i];
            self.expected.push(self.projector.place(&t.last_box, t.kf.position(), t.class));
        }
    }

    /// Drop the tracks the lifecycle deleted, freeing their gallery slots.
    fn remove_deleted(&mut self) {
        let gallery = &mut self.gallery;
        self.tracks.retain(|t| {
            if t.deleted {
                gallery.close(&t.ring);
            }
            !t.deleted
        });
    }

    /// Fill `rows` with the unmatched tracks that pass `keep`, and `cols` with the free
    /// detections.
    fn select(&mut self, keep: impl Fn(&ViBeTrack) -> bool) {
        self.rows.clear();
        for (i, t) in self.tracks.iter().enumerate() {
            if self.assigned[i].is_none() && keep(t) {
                self.rows.push(i);
            }
        }
        self.cols.clear();
        self.cols.extend(self.det_free.iter().enumerate().filter(|(_, &f)| f).map(|(d, _)| d));
    }

    /// Track `i` took detection `d` (index `index`): filter, lifecycle, report.
    fn apply_match(&mut self, i: usize, frame: u32, d: &Detection, index: usize, features: &[f32]) {
        let c = self.config;
        let Some(l) = self.located.get(index).copied().flatten() else { return };
        if c.border && !l.clipped && self.tracks[i].whole_from.is_none() {
            // the first whole box: the filter starts again from it, as at a birth
            let t = &mut self.tracks[i];
            t.kf = fresh_filter(&c, &l);
            t.direction = None;
            t.whole_from = Some((frame, l.position));
        }
        let q = noise(&c, l.unit);
        let t = &mut self.tracks[i];
        let (from, steps) = (t.trail.last(), t.trail.since_last());
        if c.reupdate && steps > 1 {
            // roll back to the last observation and re-run the gap along a straight line
            let qp = noise(&c, t.unit);
            t.kf = t.at_last;
            for k in 1..=steps {
                let a = f64::from(k) / f64::from(steps);
                t.kf.predict(&qp);
                let z = [from[0] + a * (l.position[0] - from[0]), from[1] + a * (l.position[1] - from[1])];
                t.kf.update(z, &q);
            }
        } else {
            t.kf.update(l.position, &q);
        }
        t.at_last = t.kf;
        t.direction = direction(t.trail.previous(MOMENTUM_FRAMES), l.position).or(t.direction);
        t.trail.push(l.position);
        t.streak = if t.last_box.iou(&d.bbox) >= c.min_iou { t.streak.saturating_add(1) } else { 0 };
        t.last_box = d.bbox;
        t.unit = l.unit;
        let was_tentative = t.phase == Phase::Tentative;
        t.phase = next_phase(t.phase, Event::Matched { streak: t.streak }, &c).unwrap_or(t.phase);
        self.gallery.store(&mut t.ring, features, index);
        let mut row = self.row(i, frame, d);
        let t = &mut self.tracks[i];
        if !(c.border && l.clipped) {
            t.last_whole = (frame, t.kf.position(), t.kf.velocity());
        } else if row.ground.is_some() {
            // dead reckoning from the last whole box: the filter follows the clipped box for the
            // association, but its position is the visible part's (a track never whole stays
            // where it was born: measured better on dense traffic than the visible part)
            let (f0, [x, y], [vx, vy]) = t.last_whole;
            let k = f64::from(frame.saturating_sub(f0));
            if k * vx.hypot(vy) <= CLIPPED_REACH_M {
                row.ground = Some(GroundPoint::new(x + k * vx, y + k * vy));
                row.velocity = Some((vx * c.frame_rate, vy * c.frame_rate));
            } else {
                (row.ground, row.velocity, row.sigma_m) = (None, None, None);
            }
        }
        // a track born cut by the border holds its rows until it has been whole for as long
        // as a confirmation takes, then gives the clipped ones their place on its path
        let settled = t.whole_from.is_some_and(|(f, _)| frame >= f + c.confirm_after());
        // (and no longer than its history holds: a box cut for that long gives its rows as they
        // are, without a ground point before the first whole box)
        let hold = c.border && c.backfill && self.projector.on_ground() && !settled && !t.history.is_full();
        match (was_tentative, t.phase) {
            (true, Phase::Confirmed) => {
                t.id = self.next_id;
                self.next_id = self.next_id.wrapping_add(1).max(1);
                if hold {
                    remember(&mut t.history, row);
                } else {
                    self.release(i, c.backfill, frame, Some(row));
                }
            }
            (true, _) => remember(&mut t.history, row),
            _ if hold => remember(&mut t.history, row),
            _ => self.release(i, c.backfill, frame, Some(row)),
        }
    }

    /// Report track `i`'s held rows (its backfill; with `backfill`) and then `row`. Held rows
    /// without a ground point (their box was cut by the border before the track's first whole
    /// one) are placed on the line through the first whole box and the latest one.
    fn release(&mut self, i: usize, backfill: bool, frame: u32, row: Option<Track>) {
        let rate = self.config.frame_rate;
        let t = &mut self.tracks[i];
        let id = t.id;
        if backfill {
            // the chord from the first whole box to the latest one: measured, not the filter's
            // velocity, which is still rising from the restart
            let (first, on_ground) = (t.whole_from, self.projector.on_ground());
            let seen = frame.saturating_sub(t.trail.since_last());
            let [vx, vy] = match first {
                Some((f, p)) if seen > f => {
                    let (q, k) = (t.trail.last(), f64::from(seen - f));
                    [(q[0] - p[0]) / k, (q[1] - p[1]) / k]
                }
                _ => t.kf.velocity(),
            };
            let sigma_m = row.and_then(|r| r.sigma_m);
            let speed = vx.hypot(vy);
            self.out.extend(t.history.iter().map(|r| match first {
                // rows from before the first whole box, within reach of it
                Some((f, [x, y])) if on_ground && r.frame < f && f64::from(f - r.frame) * speed <= CLIPPED_REACH_M => {
                    let k = f64::from(r.frame) - f64::from(f);
                    Track {
                        id,
                        ground: Some(GroundPoint::new(x + k * vx, y + k * vy)),
                        velocity: Some((vx * rate, vy * rate)),
                        sigma_m: sigma_m.or(r.sigma_m),
                        ..*r
                    }
                }
                Some((f, _)) if on_ground && r.frame < f => {
                    Track { id, ground: None, velocity: None, sigma_m: None, ..*r }
                }
                _ => Track { id, ..*r },
            }));
        }
        t.history.clear();
        if let Some(row) = row {
            self.out.push(Track { id, ..row });
        }
    }

    /// The row of track `i` in `frame`, matched to `d`.
    fn row(&self, i: usize, frame: u32, d: &Detection) -> Track {
        let t = &self.tracks[i];
        let (ground, velocity, sigma_m) = if self.projector.on_ground() {
            let [x, y] = t.kf.position();
            let [vx, vy] = t.kf.velocity();
            let [pxx, pyy] = t.kf.position_variance();
            let v =
                (Some((vx * self.config.frame_rate, vy * self.config.frame_rate)), Some((0.5 * (pxx + pyy)).sqrt()));
            (Some(GroundPoint::new(x, y)), v.0, v.1)
        } else {
            (None, None, None)
        };
        Track { id: t.id, frame, class: t.class, bbox: d.bbox, ground, velocity, sigma_m, observed: true }
    }

    /// A tentative track from the unmatched detection `d` (index `index`).
    fn birth(&mut self, frame: u32, d: &Detection, index: usize, features: &[f32]) {
        let Some(l) = self.located.get(index).copied().flatten() else { return };
        let c = self.config;
        let ring = self.gallery.open(self.tracks.len());
        let mut t = ViBeTrack {
            id: 0,
            class: d.class,
            phase: Phase::Tentative,
            deleted: false,
            kf: fresh_filter(&c, &l),
            at_last: fresh_filter(&c, &l),
            trail: Trail::new(l.position),
            direction: None,
            unit: l.unit,
            last_box: d.bbox,
            streak: 0,
            ring,
            history: History::new(),
            last_whole: (frame, l.position, [0.0, 0.0]),
            whole_from: (!(c.border && l.clipped)).then_some((frame, l.position)),
        };
        self.gallery.store(&mut t.ring, features, index);
        self.tracks.push(t);
        let i = self.tracks.len() - 1;
        let row = self.row(i, frame, d);
        remember(&mut self.tracks[i].history, row);
    }
}

/// A new track's filter at `l`: at rest, with a position and a (wide) velocity uncertainty in
/// units of the object's height.
fn fresh_filter(c: &ViBeConfig, l: &Located) -> ConstantVelocity<2> {
    let (p, v) = (2.0 * c.std_position * l.unit, 10.0 * c.std_velocity * l.unit);
    ConstantVelocity::new(l.position, [(p * p, v * v); 2])
}

/// The Kalman noise of a track whose object is `unit` high (tracking units).
fn noise(c: &ViBeConfig, unit: f64) -> [AxisNoise; 2] {
    [AxisNoise::from_std(c.std_position, c.std_velocity, c.std_measurement, unit); 2]
}

impl<P: Projector> FrameTracker for ViBeTracker<P> {
    fn update(&mut self, frame: u32, detections: &[Detection]) -> &[Track] {
        self.step(frame, detections, &[])
    }

    fn skip(&mut self, frame: u32) {
        self.skip_frame(frame);
    }

    fn compensate(&mut self, motion: &ImageMotion) {
        ViBeTracker::compensate(self, motion);
    }

    fn idle(&self) -> bool {
        self.tracks.is_empty()
    }
}

#[cfg(test)]
mod tests;
