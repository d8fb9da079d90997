//! The ViBe tracker, as the paper's appendix describes it, over one [`Projector`] so that the
//! same logic tracks in image pixels or on the ground plane in metres.
//!
//! Per frame: every track's Kalman filter predicts; then three association stages, each over
//! what the stages before it left unmatched —
//! 1. appearance (only when the detections carry features): the minimum cosine distance between
//!    the detection's feature and the track's stored ones, gated by a radius around the
//!    prediction and by a cosine threshold; Hungarian;
//! 2. IOU against each track's last matched box — moved to the Kalman prediction in image space —
//!    for the tracks matched in the previous frame (gated by appearance when there are
//!    features); Hungarian;
//! 3. nearest neighbour, confirmed tracks only, by Mahalanobis distance to the prediction, gated
//!    at the 95% χ² quantile.
//!
//! Then the lifecycle: an unmatched detection starts a tentative track; a track is confirmed once
//! its matches have overlapped its previous box (IoU ≥ `min_iou`) more than `confirm_after` frames
//! in a row; a tentative track that misses a frame is deleted; a confirmed one is lost while it
//! misses and deleted after `max_missed` frames. Only confirmed tracks are reported. A track
//! never takes a detection of another class.
//!
//! Every gate and noise is measured in object heights (the box height in image space, the
//! class's height in metres on the ground), so one parameter set serves both spaces.

use super::assign::{Assigner, CostMatrix};
use super::boxes::centred_at;
use super::kalman::{AxisNoise, ConstantVelocity};
use super::{remember, FrameTracker, History};
use vibe_shared::{BBox, Detection, GroundPoint, RoadUserClass, Track};

/// Every threshold of the ViBe tracker, with its default and where the default comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViBeConfig {
    /// A track is confirmed after more than this many consecutive overlapping matches
    /// (default 5: the paper's "more than five consecutive IOU associations").
    pub confirm_after: u32,
    /// Frames a confirmed track may miss before it is deleted (default 30: DeepSORT's
    /// `max_age`).
    pub max_missed: u32,
    /// Minimum IoU of a stage 2 match and of an overlap that counts towards confirmation
    /// (default 0.3: SORT's threshold).
    pub min_iou: f64,
    /// Maximum cosine distance of an appearance match (default 0.2: DeepSORT's).
    pub max_cosine: f32,
    /// Stage 1 gate: maximum distance of a detection from the track's prediction, in object
    /// heights (default 1.0).
    pub appearance_radius: f64,
    /// Stage 3 gate on the squared Mahalanobis distance to the prediction (default 5.991: the
    /// 95% quantile of χ² with 2 degrees of freedom).
    pub nn_gate: f64,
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
    /// those rows are up to `confirm_after + 1` frames late; false reports strictly online).
    pub backfill: bool,
    /// Input frame rate, to report ground-plane velocities in m/s (default 15 Hz: the edge's).
    pub frame_rate: f64,
    /// Tracks and detections per frame the buffers are sized for (more grows them once;
    /// default 64).
    pub capacity: usize,
}

impl Default for ViBeConfig {
    fn default() -> Self {
        Self {
            confirm_after: 5,
            max_missed: 30,
            min_iou: 0.3,
            max_cosine: 0.2,
            appearance_radius: 1.0,
            nn_gate: 5.991,
            std_position: 1.0 / 20.0,
            std_velocity: 1.0 / 160.0,
            std_measurement: 1.0 / 20.0,
            feature_dim: 0,
            feature_budget: 100,
            backfill: true,
            frame_rate: 15.0,
            capacity: 64,
        }
    }
}

/// Where a detection is in the tracking space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Located {
    /// The position the Kalman filter measures (pixels or metres).
    pub position: [f64; 2],
    /// The object's height in the same units: the scale of every gate and noise.
    pub unit: f64,
}

/// The tracking space: where a detection is, in the units the tracker works in.
pub trait Projector {
    /// The detection's position and scale, or `None` when it has none in this space (a box
    /// that maps nowhere on the ground); such detections are ignored.
    fn locate(&self, detection: &Detection) -> Option<Located>;
    /// Whether positions are ground-plane metres (then reported in [`Track::ground`]).
    fn on_ground(&self) -> bool;
}

/// Image space: the box centre in pixels, scaled by the box height.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ImageSpace;

impl Projector for ImageSpace {
    fn locate(&self, d: &Detection) -> Option<Located> {
        let c = d.bbox.centre();
        (d.bbox.h > 0.0 && c.u.is_finite() && c.v.is_finite()).then_some(Located { position: [c.u, c.v], unit: d.bbox.h })
    }

    fn on_ground(&self) -> bool {
        false
    }
}

/// The ground plane: a box mapped to metres by `map` (a camera model), scaled by the class's
/// height (a pedestrian's when the class is unknown).
#[derive(Debug, Clone, Copy)]
pub struct GroundPlane<F>(pub F);

impl<F: Fn(&BBox, Option<RoadUserClass>) -> Option<GroundPoint>> Projector for GroundPlane<F> {
    fn locate(&self, d: &Detection) -> Option<Located> {
        let g = (self.0)(&d.bbox, d.class)?;
        let unit = d.class.unwrap_or(RoadUserClass::Pedestrian).height_m();
        (g.x.is_finite() && g.y.is_finite()).then_some(Located { position: [g.x, g.y], unit })
    }

    fn on_ground(&self) -> bool {
        true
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
        (Phase::Tentative, Event::Matched { streak }) if streak > c.confirm_after => Some(Phase::Confirmed),
        (Phase::Tentative, Event::Matched { .. }) => Some(Phase::Tentative),
        (Phase::Tentative, Event::Missed) => None,
        (Phase::Confirmed | Phase::Lost(_), Event::Matched { .. }) => Some(Phase::Confirmed),
        (Phase::Confirmed, Event::Missed) => (c.max_missed >= 1).then_some(Phase::Lost(1)),
        (Phase::Lost(n), Event::Missed) => (n < c.max_missed).then_some(Phase::Lost(n + 1)),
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
    kf: ConstantVelocity<2>,
    /// Object height (tracking units) of the last match: the scale of this track's noise.
    unit: f64,
    last_box: BBox,
    streak: u32,
    /// Slot in the feature gallery.
    slot: usize,
    features: usize,
    next_feature: usize,
    history: History,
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
    det_norm: Vec<f32>,
    assigned: Vec<Option<(usize, Stage)>>,
    rows: Vec<usize>,
    cols: Vec<usize>,
    cost: CostMatrix,
    assigner: Assigner,
    /// `feature_budget × feature_dim` floats per slot, unit length.
    gallery: Vec<f32>,
    free_slots: Vec<usize>,
    stage_counts: [u64; 3],
    out: Vec<Track>,
}

impl<P: Projector> ViBeTracker<P> {
    /// A tracker with `config` in the space of `projector`.
    pub fn new(config: ViBeConfig, projector: P) -> Self {
        let n = config.capacity.max(1);
        let slot_len = config.feature_budget * config.feature_dim;
        Self {
            config,
            projector,
            tracks: Vec::with_capacity(2 * n),
            next_id: 1,
            located: Vec::with_capacity(n),
            det_free: Vec::with_capacity(n),
            det_norm: Vec::with_capacity(n),
            assigned: Vec::with_capacity(2 * n),
            rows: Vec::with_capacity(2 * n),
            cols: Vec::with_capacity(n),
            cost: CostMatrix::with_capacity(2 * n, n),
            assigner: Assigner::with_capacity(2 * n),
            gallery: vec![0.0; 2 * n * slot_len],
            free_slots: (0..2 * n).rev().collect(),
            stage_counts: [0; 3],
            out: Vec::with_capacity(n * (config.confirm_after as usize + 2)),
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
        let dim = self.config.feature_dim;
        let with_features = dim > 0 && !detections.is_empty() && features.len() == detections.len() * dim;
        self.step(frame, detections, if with_features { features } else { &[] })
    }

    fn noise(&self, unit: f64) -> [AxisNoise; 2] {
        let c = &self.config;
        [AxisNoise::from_std(c.std_position, c.std_velocity, c.std_measurement, unit); 2]
    }

    fn step(&mut self, frame: u32, detections: &[Detection], features: &[f32]) -> &[Track] {
        let c = self.config;
        self.out.clear();
        self.located.clear();
        self.located.extend(detections.iter().map(|d| self.projector.locate(d)));
        self.det_free.clear();
        self.det_free.extend(self.located.iter().map(Option::is_some));
        for t in &mut self.tracks {
            let noise = [AxisNoise::from_std(c.std_position, c.std_velocity, c.std_measurement, t.unit); 2];
            t.kf.predict(&noise);
        }
        self.assigned.clear();
        self.assigned.resize(self.tracks.len(), None);
        let with_features = !features.is_empty();
        if with_features {
            self.det_norm.clear();
            let dim = c.feature_dim;
            self.det_norm.extend(features.chunks_exact(dim).map(|f| f.iter().map(|x| x * x).sum::<f32>().sqrt()));
        }

        // stage 1: appearance, gated by a radius around the prediction
        if with_features {
            self.select(|_| true);
            let (tracks, located, dets, rows, cols) = (&self.tracks, &self.located, detections, &self.rows, &self.cols);
            let (gallery, norms, dim) = (&self.gallery, &self.det_norm, c.feature_dim);
            self.cost.fill(rows.len(), cols.len(), |r, k| {
                let (t, d) = (&tracks[rows[r]], cols[k]);
                let Some(l) = located[d] else { return f64::INFINITY };
                let p = t.kf.position();
                let far = (p[0] - l.position[0]).hypot(p[1] - l.position[1]) > c.appearance_radius * t.unit;
                if t.class != dets[d].class || far {
                    return f64::INFINITY;
                }
                let cos = cosine_distance(t, gallery, &c, &features[d * dim..(d + 1) * dim], norms[d]);
                if cos <= c.max_cosine {
                    f64::from(cos)
                } else {
                    f64::INFINITY
                }
            });
            let pairs = self.assigner.hungarian(&self.cost, f64::INFINITY);
            mark(pairs, &self.rows, &self.cols, &mut self.assigned, &mut self.det_free, Stage::Appearance);
        }

        // stage 2: IOU against the last matched box, for the tracks matched in the last frame
        // (DeepSORT's rule: a lost track's box says little), gated by appearance
        self.select(|t| !matches!(t.phase, Phase::Lost(_)));
        let on_ground = self.projector.on_ground();
        {
            let (tracks, dets, rows, cols) = (&self.tracks, detections, &self.rows, &self.cols);
            let (gallery, norms, dim) = (&self.gallery, &self.det_norm, c.feature_dim);
            self.cost.fill(rows.len(), cols.len(), |r, k| {
                let (t, d) = (&tracks[rows[r]], cols[k]);
                let iou = reference_box(t, on_ground).iou(&dets[d].bbox);
                if t.class != dets[d].class || iou < c.min_iou {
                    return f64::INFINITY;
                }
                if with_features && cosine_distance(t, gallery, &c, &features[d * dim..(d + 1) * dim], norms[d]) > c.max_cosine {
                    return f64::INFINITY;
                }
                1.0 - iou
            });
        }
        let pairs = self.assigner.hungarian(&self.cost, f64::INFINITY);
        mark(pairs, &self.rows, &self.cols, &mut self.assigned, &mut self.det_free, Stage::Iou);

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
                let noise = [AxisNoise::from_std(c.std_position, c.std_velocity, c.std_measurement, t.unit); 2];
                let m = t.kf.mahalanobis_sq(&l.position, &noise);
                if m <= c.nn_gate {
                    m
                } else {
                    f64::INFINITY
                }
            });
        }
        let pairs = self.assigner.greedy(&self.cost, f64::INFINITY);
        mark(pairs, &self.rows, &self.cols, &mut self.assigned, &mut self.det_free, Stage::Nearest);

        // lifecycle
        for i in 0..self.tracks.len() {
            match self.assigned[i] {
                Some((d, stage)) => {
                    self.stage_counts[stage as usize] += 1;
                    self.apply_match(i, frame, &detections[d], d, features)
                }
                None => {
                    let t = &mut self.tracks[i];
                    if let Some(p) = next_phase(t.phase, Event::Missed, &c) {
                        t.phase = p;
                    } else {
                        t.phase = Phase::Lost(u32::MAX); // marked for deletion below
                    }
                }
            }
        }
        let free_slots = &mut self.free_slots;
        self.tracks.retain(|t| {
            let keep = t.phase != Phase::Lost(u32::MAX);
            if !keep {
                free_slots.push(t.slot);
            }
            keep
        });
        for d in 0..detections.len() {
            if self.det_free[d] {
                self.birth(frame, &detections[d], d, features);
            }
        }
        &self.out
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
        let noise = self.noise(l.unit);
        let t = &mut self.tracks[i];
        t.kf.update(l.position, &noise);
        t.streak = if t.last_box.iou(&d.bbox) >= c.min_iou { t.streak + 1 } else { 0 };
        t.last_box = d.bbox;
        t.unit = l.unit;
        let was_tentative = t.phase == Phase::Tentative;
        t.phase = next_phase(t.phase, Event::Matched { streak: t.streak }, &c).unwrap_or(t.phase);
        store_feature(t, &mut self.gallery, &c, features, index);
        let row = self.row(i, frame, d);
        let t = &mut self.tracks[i];
        match (was_tentative, t.phase) {
            (true, Phase::Confirmed) => {
                t.id = self.next_id;
                self.next_id += 1;
                let id = t.id;
                if c.backfill {
                    self.out.extend(t.history.iter().map(|r| Track { id, ..*r }));
                }
                t.history.clear();
                self.out.push(Track { id, ..row });
            }
            (true, _) => remember(&mut t.history, row),
            _ => self.out.push(row),
        }
    }

    /// The row of track `i` in `frame`, matched to `d`.
    fn row(&self, i: usize, frame: u32, d: &Detection) -> Track {
        let t = &self.tracks[i];
        let (ground, velocity) = if self.projector.on_ground() {
            let [x, y] = t.kf.position();
            let [vx, vy] = t.kf.velocity();
            (Some(GroundPoint::new(x, y)), Some((vx * self.config.frame_rate, vy * self.config.frame_rate)))
        } else {
            (None, None)
        };
        Track { id: t.id, frame, class: t.class, bbox: d.bbox, ground, velocity }
    }

    /// A tentative track from the unmatched detection `d` (index `index`).
    fn birth(&mut self, frame: u32, d: &Detection, index: usize, features: &[f32]) {
        let Some(l) = self.located.get(index).copied().flatten() else { return };
        let c = self.config;
        let slot_len = c.feature_budget * c.feature_dim;
        let slot = match self.free_slots.pop() {
            Some(s) => s,
            None => {
                // past the capacity: one more slot (a track count beyond any seen before)
                let s = self.tracks.len();
                self.gallery.resize(self.gallery.len().max((s + 1) * slot_len), 0.0);
                s
            }
        };
        let (p, v) = (2.0 * c.std_position * l.unit, 10.0 * c.std_velocity * l.unit);
        let mut t = ViBeTrack {
            id: 0,
            class: d.class,
            phase: Phase::Tentative,
            kf: ConstantVelocity::new(l.position, [(p * p, v * v); 2]),
            unit: l.unit,
            last_box: d.bbox,
            streak: 0,
            slot,
            features: 0,
            next_feature: 0,
            history: History::new(),
        };
        store_feature(&mut t, &mut self.gallery, &c, features, index);
        self.tracks.push(t);
        let i = self.tracks.len() - 1;
        let row = self.row(i, frame, d);
        remember(&mut self.tracks[i].history, row);
    }
}

/// The box stage 2 compares with: the last matched box, moved to the Kalman prediction in image
/// space (where the filter's position is the box centre); unmoved on the ground plane.
fn reference_box(t: &ViBeTrack, on_ground: bool) -> BBox {
    if on_ground {
        t.last_box
    } else {
        let [u, v] = t.kf.position();
        centred_at(&t.last_box, u, v)
    }
}

/// Record the pairs of one stage: `pairs` index `rows` (tracks) and `cols` (detections).
fn mark(
    pairs: &[(usize, usize)],
    rows: &[usize],
    cols: &[usize],
    assigned: &mut [Option<(usize, Stage)>],
    det_free: &mut [bool],
    stage: Stage,
) {
    for &(r, k) in pairs {
        let (t, d) = (rows[r], cols[k]);
        assigned[t] = Some((d, stage));
        det_free[d] = false;
    }
}

/// The smallest cosine distance between `feature` (whose length is `norm`) and the track's
/// stored features (unit length); 1 when the track has none or the feature is zero.
fn cosine_distance(t: &ViBeTrack, gallery: &[f32], c: &ViBeConfig, feature: &[f32], norm: f32) -> f32 {
    let dim = c.feature_dim;
    if norm <= 0.0 || dim == 0 {
        return 1.0;
    }
    let start = t.slot * c.feature_budget * dim;
    (0..t.features)
        .filter_map(|k| gallery.get(start + k * dim..start + (k + 1) * dim))
        .map(|g| 1.0 - g.iter().zip(feature).map(|(a, b)| a * b).sum::<f32>() / norm)
        .fold(1.0, f32::min)
}

/// Store detection `index`'s feature (normalised) in the track's ring of `feature_budget`.
fn store_feature(t: &mut ViBeTrack, gallery: &mut [f32], c: &ViBeConfig, features: &[f32], index: usize) {
    let dim = c.feature_dim;
    if dim == 0 || c.feature_budget == 0 {
        return;
    }
    let Some(f) = features.get(index * dim..(index + 1) * dim) else { return };
    let norm = f.iter().map(|x| x * x).sum::<f32>().sqrt();
    if !(norm > 0.0 && norm.is_finite()) {
        return;
    }
    let start = (t.slot * c.feature_budget + t.next_feature) * dim;
    if let Some(slot) = gallery.get_mut(start..start + dim) {
        slot.iter_mut().zip(f).for_each(|(g, x)| *g = x / norm);
        t.next_feature = (t.next_feature + 1) % c.feature_budget;
        t.features = (t.features + 1).min(c.feature_budget);
    }
}

impl<P: Projector> FrameTracker for ViBeTracker<P> {
    fn update(&mut self, frame: u32, detections: &[Detection]) -> &[Track] {
        self.step(frame, detections, &[])
    }
}
