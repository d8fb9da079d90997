//! Baseline: Deep SORT (Wojke, Bewley & Paulus, ICIP 2017) as its reference implementation
//! `nwojke/deep_sort` runs it, in image space, with any appearance embedding.
//! The rule book (state, association, lifecycle, output, differences from the reference) is
//! `docs/deep-sort.md`, included below.
#![doc = include_str!("../../../docs/deep-sort.md")]

use super::assign::{Assigner, CostMatrix};
use super::gallery::{frame_features, mark, Gallery, Ring};
use super::kalman::{AxisNoise, ConstantVelocity};
use super::{remember, FrameTracker, History, HISTORY};
use vibe_shared::{BBox, Detection, RoadUserClass, Track};

/// The cost the reference gives a pair its gates forbid (`linear_assignment.INFTY_COST`).
pub const GATED_COST: f64 = 1e5;

/// The 95 % quantile of χ² with 4 degrees of freedom (`kalman_filter.chi2inv95[4]`).
pub const CHI2_95_4DOF: f64 = 9.4877;

/// Fixed standard deviations of the aspect axis (`kalman_filter.py`): initial position and
/// velocity, process noise on position and velocity, measurement.
const ASPECT_INITIAL: (f64, f64) = (1e-2, 1e-5);
const ASPECT_PROCESS: (f64, f64) = (1e-2, 1e-5);
const ASPECT_MEASUREMENT: f64 = 1e-1;

/// Margin `min_cost_matching` adds to the threshold when clipping costs above it.
const CLIP_MARGIN: f64 = 1e-5;

/// Deep SORT's parameters, each with its default and where the default comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeepSortConfig {
    /// Maximum cosine distance of an appearance match (default 0.2: `deep_sort_app.py`'s
    /// `--max_cosine_distance`).
    pub max_cosine: f32,
    /// Features kept per track, the most recent (default 100: the paper's gallery budget
    /// L_k = 100 and the README's `--nn_budget=100`; the app's default is no budget).
    pub feature_budget: usize,
    /// Maximum IOU distance (1 − IoU) of an IOU match (default 0.7: `Tracker`'s
    /// `max_iou_distance`).
    pub max_iou_distance: f64,
    /// Frames a confirmed track may miss; it is deleted at the miss after that, and the cascade
    /// has this many levels (default 30: the paper's A_max = 30; `Tracker`'s default is 70).
    pub max_age: u32,
    /// Hits (its first detection counts one) after which a tentative track is confirmed (default
    /// 3: `Tracker`'s `n_init` and the paper's "first three frames").
    pub n_init: u32,
    /// Gate on the squared Mahalanobis distance of a detection's (x, y, a, h) from the
    /// prediction (default 9.4877: `chi2inv95[4]`, the paper's t⁽¹⁾).
    pub gating_threshold: f64,
    /// Position noise weight: the standard deviation of x, y and h noise is this times the
    /// height, process and measurement alike (default 1/20: `_std_weight_position`).
    pub std_weight_position: f64,
    /// Velocity noise weight: the standard deviation of the velocity noise is this times the
    /// height (default 1/160: `_std_weight_velocity`).
    pub std_weight_velocity: f64,
    /// Detections scoring below this are ignored (default 0: none; `deep_sort_app.py` uses 0.8
    /// by default, its README 0.3 with its own detector).
    pub min_confidence: f64,
    /// Length of an appearance feature; 0 when detections carry none (default 0).
    pub feature_dim: usize,
    /// Report a track's rows from before its confirmation when it is confirmed (default false,
    /// as the reference: strictly online; true matches the [`FrameTracker`] backfill that
    /// ViBe does). At most [`HISTORY`] rows are kept.
    pub backfill: bool,
    /// Tracks and detections per frame the buffers are sized for (more grows them once;
    /// default 64).
    pub capacity: usize,
}

impl Default for DeepSortConfig {
    fn default() -> Self {
        Self {
            max_cosine: 0.2,
            feature_budget: 100,
            max_iou_distance: 0.7,
            max_age: 30,
            n_init: 3,
            gating_threshold: CHI2_95_4DOF,
            std_weight_position: 1.0 / 20.0,
            std_weight_velocity: 1.0 / 160.0,
            min_confidence: 0.0,
            feature_dim: 0,
            backfill: false,
            capacity: 64,
        }
    }
}

/// A box as Deep SORT's measurement (`to_xyah`): centre x, centre y, aspect w / h, height.
/// `None` for a box with no positive, finite size.
pub(super) fn to_xyah(b: &BBox) -> Option<[f64; 4]> {
    let z = [b.x + 0.5 * b.w, b.y + 0.5 * b.h, b.w / b.h, b.h];
    (b.w > 0.0 && b.h > 0.0 && z.iter().all(|v| v.is_finite())).then_some(z)
}

/// The box of a state (x, y, a, h) (`to_tlwh`); `None` when it is no box.
pub(super) fn from_xyah([x, y, a, h]: [f64; 4]) -> Option<BBox> {
    let w = a * h;
    (w > 0.0 && h > 0.0 && w.is_finite() && h.is_finite() && x.is_finite() && y.is_finite())
        .then(|| BBox::new(x - 0.5 * w, y - 0.5 * h, w, h))
}

/// The noise of a track whose estimated height is `h`: process noise for `predict` and the
/// measurement noise of `project` (`kalman_filter.py`).
pub(super) fn noise(c: &DeepSortConfig, h: f64) -> [AxisNoise; 4] {
    let (p, v) = (c.std_weight_position, c.std_weight_velocity);
    let xyh = AxisNoise::from_std(p, v, p, h);
    let a = AxisNoise::from_std(ASPECT_PROCESS.0, ASPECT_PROCESS.1, ASPECT_MEASUREMENT, 1.0);
    [xyh, xyh, a, xyh]
}

/// The initial covariance of a track born at measurement `z` (`KalmanFilter.initiate`).
pub(super) fn initial_variance(c: &DeepSortConfig, z: &[f64; 4]) -> [(f64, f64); 4] {
    let h = z[3];
    let xyh = ((2.0 * c.std_weight_position * h).powi(2), (10.0 * c.std_weight_velocity * h).powi(2));
    [xyh, xyh, (ASPECT_INITIAL.0.powi(2), ASPECT_INITIAL.1.powi(2)), xyh]
}

/// One track (`track.Track`).
#[derive(Debug, Clone)]
struct DeepSortTrack {
    id: u32,
    class: Option<RoadUserClass>,
    kf: ConstantVelocity<4>,
    hits: u32,
    time_since_update: u32,
    confirmed: bool,
    deleted: bool,
    /// Its features in the gallery.
    ring: Ring,
    history: History,
}

/// The Deep SORT tracker.
#[derive(Debug, Clone)]
pub struct DeepSortTracker {
    config: DeepSortConfig,
    tracks: Vec<DeepSortTrack>,
    next_id: u32,
    // per-frame buffers, sized once
    /// Each detection's measurement (x, y, a, h), `None` when it is ignored.
    measured: Vec<Option<[f64; 4]>>,
    det_free: Vec<bool>,
    assigned: Vec<Option<usize>>,
    rows: Vec<usize>,
    cols: Vec<usize>,
    cost: CostMatrix,
    assigner: Assigner,
    gallery: Gallery,
    match_counts: [u64; 2],
    out: Vec<Track>,
}

impl DeepSortTracker {
    /// A tracker with `config`, buffers sized for `config.capacity` objects.
    pub fn new(config: DeepSortConfig) -> Self {
        let n = config.capacity.max(1);
        let rows_per_track = if config.backfill { (config.n_init as usize).min(HISTORY) + 1 } else { 1 };
        Self {
            config,
            tracks: Vec::with_capacity(2 * n),
            next_id: 1,
            measured: Vec::with_capacity(n),
            det_free: Vec::with_capacity(n),
            assigned: Vec::with_capacity(2 * n),
            rows: Vec::with_capacity(2 * n),
            cols: Vec::with_capacity(n),
            cost: CostMatrix::with_capacity(2 * n, n),
            assigner: Assigner::with_capacity(2 * n),
            gallery: Gallery::new(config.feature_dim, config.feature_budget, 2 * n),
            match_counts: [0; 2],
            out: Vec::with_capacity(2 * n * rows_per_track),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &DeepSortConfig {
        &self.config
    }

    /// How many matches each step made so far: the appearance cascade, the IOU step.
    pub fn match_counts(&self) -> [u64; 2] {
        self.match_counts
    }

    /// Track one frame whose detections carry appearance features: `features` holds
    /// `feature_dim` numbers per detection, row after row (as
    /// [`ViBeTracker::update_with_features`](super::ViBeTracker::update_with_features)).
    /// Features of another length (or none) make this frame skip the appearance cascade and run
    /// the IOU step over all tracks.
    pub fn update_with_features(&mut self, frame: u32, detections: &[Detection], features: &[f32]) -> &[Track] {
        self.step(frame, detections, frame_features(features, self.config.feature_dim, detections.len()))
    }

    fn step(&mut self, frame: u32, detections: &[Detection], features: &[f32]) -> &[Track] {
        let c = self.config;
        self.out.clear();
        self.measured.clear();
        self.measured
            .extend(detections.iter().map(|d| if d.score < c.min_confidence { None } else { to_xyah(&d.bbox) }));
        self.det_free.clear();
        self.det_free.extend(self.measured.iter().map(Option::is_some));

        // predict (`Tracker.predict`); a state that is no longer a box ends its track
        let gallery = &mut self.gallery;
        self.tracks.retain_mut(|t| {
            t.kf.predict(&noise(&c, t.kf.position()[3]));
            t.time_since_update = t.time_since_update.saturating_add(1);
            let alive = from_xyah(t.kf.position()).is_some();
            if !alive {
                gallery.close(&t.ring);
            }
            alive
        });
        self.assigned.clear();
        self.assigned.resize(self.tracks.len(), None);

        let with_features = !features.is_empty();
        if with_features {
            self.gallery.set_frame(features);
            self.cascade(detections, features);
        }
        self.iou_matching(detections, with_features);

        // lifecycle (`Track.update`, `Track.mark_missed`)
        for i in 0..self.tracks.len() {
            match self.assigned[i] {
                Some(d) => self.apply_match(i, frame, d, features),
                None => {
                    let t = &mut self.tracks[i];
                    if !t.confirmed || t.time_since_update > c.max_age {
                        t.deleted = true;
                    }
                }
            }
        }
        let gallery = &mut self.gallery;
        self.tracks.retain(|t| {
            if t.deleted {
                gallery.close(&t.ring);
            }
            !t.deleted
        });
        for (d, det) in detections.iter().enumerate() {
            if self.det_free[d] {
                self.birth(frame, det, d, features);
            }
        }
        &self.out
    }

    /// The matching cascade (`linear_assignment.matching_cascade`) over the confirmed tracks.
    fn cascade(&mut self, detections: &[Detection], features: &[f32]) {
        let c = self.config;
        let max_cosine = f64::from(c.max_cosine);
        for level in 1..=c.max_age {
            self.cols.clear();
            self.cols.extend(self.det_free.iter().enumerate().filter(|(_, &f)| f).map(|(d, _)| d));
            if self.cols.is_empty() {
                break;
            }
            self.rows.clear();
            for (i, t) in self.tracks.iter().enumerate() {
                if t.confirmed && self.assigned[i].is_none() && t.time_since_update == level {
                    self.rows.push(i);
                }
            }
            if self.rows.is_empty() {
                continue;
            }
            let (tracks, measured, rows, cols) = (&self.tracks, &self.measured, &self.rows, &self.cols);
            let gallery = &self.gallery;
            self.cost.fill(rows.len(), cols.len(), |r, k| {
                let (t, d) = (&tracks[rows[r]], cols[k]);
                // cols only hold measured detections
                let Some(z) = measured[d] else { return clip(GATED_COST, max_cosine) };
                let gated = t.class != detections[d].class
                    || t.kf.mahalanobis_sq(&z, &noise(&c, t.kf.position()[3])) > c.gating_threshold;
                // nothing to compare (no feature on either side): no appearance match
                let cost = match gallery.distance(&t.ring, features, d) {
                    Some(cos) if !gated => f64::from(cos),
                    _ => GATED_COST,
                };
                clip(cost, max_cosine)
            });
            let pairs = self.assigner.hungarian(&self.cost, max_cosine + CLIP_MARGIN);
            self.match_counts[0] += pairs.len() as u64;
            mark(pairs, &self.rows, &self.cols, &mut self.assigned, &mut self.det_free, |d| d);
        }
    }

    /// The IOU step (`min_cost_matching` with `iou_cost`): tentative tracks and tracks that
    /// missed only this frame, or every track when the frame has no features.
    fn iou_matching(&mut self, detections: &[Detection], with_features: bool) {
        let c = self.config;
        self.rows.clear();
        for (i, t) in self.tracks.iter().enumerate() {
            if self.assigned[i].is_none() && (!with_features || !t.confirmed || t.time_since_update == 1) {
                self.rows.push(i);
            }
        }
        self.cols.clear();
        self.cols.extend(self.det_free.iter().enumerate().filter(|(_, &f)| f).map(|(d, _)| d));
        if self.rows.is_empty() || self.cols.is_empty() {
            return;
        }
        let (tracks, rows, cols) = (&self.tracks, &self.rows, &self.cols);
        self.cost.fill(rows.len(), cols.len(), |r, k| {
            let (t, d) = (&tracks[rows[r]], &detections[cols[k]]);
            let cost = match from_xyah(t.kf.position()) {
                Some(b) if t.time_since_update <= 1 && t.class == d.class => 1.0 - b.iou(&d.bbox),
                _ => GATED_COST,
            };
            clip(cost, c.max_iou_distance)
        });
        let pairs = self.assigner.hungarian(&self.cost, c.max_iou_distance + CLIP_MARGIN);
        self.match_counts[1] += pairs.len() as u64;
        mark(pairs, &self.rows, &self.cols, &mut self.assigned, &mut self.det_free, |d| d);
    }

    /// Track `i` took detection `d`: filter, gallery, counters, report.
    fn apply_match(&mut self, i: usize, frame: u32, d: usize, features: &[f32]) {
        let c = self.config;
        let Some(z) = self.measured.get(d).copied().flatten() else { return };
        let t = &mut self.tracks[i];
        let q = noise(&c, t.kf.position()[3]);
        t.kf.update(z, &q);
        self.gallery.store(&mut t.ring, features, d);
        t.hits = t.hits.saturating_add(1);
        t.time_since_update = 0;
        let newly_confirmed = !t.confirmed && t.hits >= c.n_init;
        t.confirmed |= newly_confirmed;
        let Some(row) = row(t, frame) else { return };
        if newly_confirmed {
            if c.backfill {
                self.out.extend_from_slice(&t.history);
            }
            t.history.clear();
            self.out.push(row);
        } else if t.confirmed {
            self.out.push(row);
        } else if c.backfill {
            remember(&mut t.history, row);
        }
    }

    /// A tentative track from the unmatched detection `d` (`Tracker._initiate_track`).
    fn birth(&mut self, frame: u32, det: &Detection, d: usize, features: &[f32]) {
        let Some(z) = self.measured.get(d).copied().flatten() else { return };
        let c = self.config;
        let ring = self.gallery.open(self.tracks.len());
        let mut t = DeepSortTrack {
            id: self.next_id,
            class: det.class,
            kf: ConstantVelocity::new(z, initial_variance(&c, &z)),
            hits: 1,
            time_since_update: 0,
            confirmed: false,
            deleted: false,
            ring,
            history: History::new(),
        };
        self.next_id = self.next_id.wrapping_add(1).max(1);
        self.gallery.store(&mut t.ring, features, d);
        if c.backfill {
            if let Some(r) = row(&t, frame) {
                remember(&mut t.history, r);
            }
        }
        self.tracks.push(t);
    }
}

/// Clip a cost above `threshold` to `threshold + 1e-5`, as `min_cost_matching` does before its
/// assignment; pairs at that cost are dropped after it.
fn clip(cost: f64, threshold: f64) -> f64 {
    if cost > threshold || cost.is_nan() {
        threshold + CLIP_MARGIN
    } else {
        cost
    }
}

/// The reported row of track `t` in `frame`: the box of its Kalman state.
fn row(t: &DeepSortTrack, frame: u32) -> Option<Track> {
    let bbox = from_xyah(t.kf.position())?;
    Some(Track::in_image(t.id, frame, t.class, bbox))
}

impl FrameTracker for DeepSortTracker {
    /// A frame without features: no appearance cascade, the IOU step over all tracks.
    fn update(&mut self, frame: u32, detections: &[Detection]) -> &[Track] {
        self.step(frame, detections, &[])
    }

    fn idle(&self) -> bool {
        self.tracks.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(frame: u32, x: f64, y: f64, class: Option<RoadUserClass>) -> Detection {
        Detection { frame, bbox: BBox::new(x, y, 40.0, 100.0), score: 0.9, class, ground: None }
    }

    fn with_features(dim: usize) -> DeepSortConfig {
        DeepSortConfig { feature_dim: dim, ..DeepSortConfig::default() }
    }

    /// The 8-state filter of `kalman_filter.py`, written out as matrices for one step from
    /// `initiate`: predict, then the gating distance and the update, against ours.
    #[test]
    fn the_kalman_filter_is_deep_sorts() {
        let c = DeepSortConfig::default();
        let z0 = [100.0, 50.0, 0.4, 120.0];
        let mut kf = ConstantVelocity::new(z0, initial_variance(&c, &z0));
        kf.predict(&noise(&c, z0[3]));
        // reference by hand, axis x: P0 = diag((2/20·h)², (10/160·h)²); after predict
        // Pxx = p0 + v0 + q_p, Pxv = v0, Pvv = v0 + q_v
        let h: f64 = 120.0;
        let (p0, v0) = ((2.0 / 20.0 * h).powi(2), (10.0 / 160.0 * h).powi(2));
        let qp = (h / 20.0).powi(2);
        let pxx = p0 + v0 + qp;
        // aspect: fixed stds
        let axx = 1e-4 + 1e-10 + 1e-4;
        let r = (h / 20.0).powi(2);
        let z = [110.0, 50.0, 0.45, 120.0];
        let expected = (10.0f64).powi(2) / (pxx + r) + 0.05f64.powi(2) / (axx + 1e-2);
        let got = kf.mahalanobis_sq(&z, &noise(&c, kf.position()[3]));
        assert!((got - expected).abs() < 1e-9 * expected, "{got} vs {expected}");
        kf.update(z, &noise(&c, h));
        let gain = pxx / (pxx + r);
        assert!((kf.position()[0] - (100.0 + gain * 10.0)).abs() < 1e-9);
        assert!((kf.velocity()[0] - v0 / (pxx + r) * 10.0).abs() < 1e-9);
    }

    #[test]
    fn confirmed_at_n_init_hits_then_deleted_after_max_age_misses() {
        let mut t = DeepSortTracker::new(DeepSortConfig::default());
        assert!(t.update(1, &[det(1, 0.0, 0.0, None)]).is_empty());
        assert!(t.update(2, &[det(2, 2.0, 0.0, None)]).is_empty());
        let out = t.update(3, &[det(3, 4.0, 0.0, None)]).to_vec();
        assert_eq!(out.iter().map(|r| (r.id, r.frame)).collect::<Vec<_>>(), [(1, 3)], "third hit confirms");
        // the row is the Kalman state, near the detection
        assert!((out[0].bbox.x - 4.0).abs() < 2.0 && (out[0].bbox.h - 100.0).abs() < 1.0, "{:?}", out[0]);
        for f in 4..=34 {
            assert!(t.update(f, &[]).is_empty());
            assert_eq!(t.tracks.len(), usize::from(f - 3 <= 30), "frame {f}: {} misses", f - 3);
        }
    }

    #[test]
    fn backfill_reports_the_rows_before_confirmation() {
        let mut t = DeepSortTracker::new(DeepSortConfig { backfill: true, ..DeepSortConfig::default() });
        t.update(1, &[det(1, 0.0, 0.0, None)]);
        t.update(2, &[det(2, 2.0, 0.0, None)]);
        let out = t.update(3, &[det(3, 4.0, 0.0, None)]).to_vec();
        assert_eq!(out.iter().map(|r| (r.id, r.frame)).collect::<Vec<_>>(), [(1, 1), (1, 2), (1, 3)]);
    }

    #[test]
    fn a_tentative_track_dies_on_its_first_miss() {
        let mut t = DeepSortTracker::new(DeepSortConfig::default());
        t.update(1, &[det(1, 0.0, 0.0, None)]);
        t.update(2, &[det(2, 0.0, 0.0, None)]);
        t.update(3, &[]);
        assert!(t.tracks.is_empty());
        // ids are given at birth: the next track is 2
        for f in 4..=6 {
            t.update(f, &[det(f, 0.0, 0.0, None)]);
        }
        assert_eq!(t.update(7, &[det(7, 0.0, 0.0, None)])[0].id, 2);
    }

    #[test]
    fn classes_are_never_mixed() {
        let (car, person) = (Some(RoadUserClass::Car), Some(RoadUserClass::Pedestrian));
        for config in [DeepSortConfig::default(), with_features(2)] {
            let mut t = DeepSortTracker::new(config);
            for f in 1..=10 {
                t.update_with_features(f, &[det(f, 0.0, 0.0, car)], &[1.0, 0.0]);
            }
            // a pedestrian box where the car was, with the car's feature: a new track
            for f in 11..=20 {
                let out = t.update_with_features(f, &[det(f, 0.0, 0.0, person)], &[1.0, 0.0]).to_vec();
                assert!(out.iter().all(|r| r.class == person && r.id != 1), "frame {f}: {out:?}");
            }
        }
    }

    #[test]
    fn the_mahalanobis_gate_rejects_a_far_detection_with_the_same_feature() {
        let mut t = DeepSortTracker::new(with_features(2));
        for f in 1..=10 {
            t.update_with_features(f, &[det(f, 100.0, 0.0, None)], &[1.0, 0.0]);
        }
        // the object vanishes for two frames (no IOU step for it after that), then a detection
        // with its very feature appears 80 px away
        t.update(11, &[]);
        t.update(12, &[]);
        let far = [det(13, 180.0, 0.0, None)];
        let mut kf = t.tracks[0].kf;
        kf.predict(&noise(&t.config, kf.position()[3]));
        let m = kf.mahalanobis_sq(&to_xyah(&far[0].bbox).unwrap(), &noise(&t.config, kf.position()[3]));
        assert!(m > CHI2_95_4DOF, "the test's premise: {m} beyond the gate");
        assert!(t.update_with_features(13, &far, &[1.0, 0.0]).is_empty());
        let state = |t: &DeepSortTracker| t.tracks.iter().map(|t| (t.id, t.time_since_update)).collect::<Vec<_>>();
        assert_eq!(state(&t), [(1, 3), (2, 0)], "track 1 missed again, the far detection started track 2");
        // where the prediction is, the cascade (level 4) takes it back; tentative track 2 dies
        let out = t.update_with_features(14, &[det(14, 100.0, 0.0, None)], &[1.0, 0.0]).to_vec();
        assert_eq!(out.iter().map(|r| r.id).collect::<Vec<_>>(), [1]);
        assert_eq!(state(&t), [(1, 0)]);
    }

    /// Two people walk through each other at the same height; their boxes coincide in the
    /// middle frames.
    fn crossing(t: &mut DeepSortTracker, features: [f32; 4]) -> Vec<(u32, bool, u32)> {
        let mut ids = Vec::new();
        for f in 1..=40u32 {
            let x = f64::from(f);
            let dets = [det(f, 100.0 + 5.0 * x, 0.0, None), det(f, 300.0 - 5.0 * x, 0.0, None)];
            for r in t.update_with_features(f, &dets, &features) {
                ids.push((r.id, r.bbox.x + 20.0 < 220.0, f));
            }
        }
        ids
    }

    /// Track 1 starts left, track 2 right; the centres meet at x = 220 (frame 20).
    fn check_crossing(ids: &[(u32, bool, u32)]) {
        for &(id, left, f) in ids {
            if f < 18 {
                assert_eq!(left, id == 1, "frame {f}: {ids:?}");
            } else if f > 22 {
                assert_eq!(left, id == 2, "frame {f}: identities swapped: {ids:?}");
            }
        }
        assert!(ids.iter().filter(|r| r.2 > 22).count() >= 2 * 16, "both tracked after the crossing");
    }

    #[test]
    fn distinct_features_keep_identities_through_a_crossing() {
        let mut t = DeepSortTracker::new(with_features(2));
        check_crossing(&crossing(&mut t, [1.0, 0.0, 0.0, 1.0]));
        // after the two tentative frames, every match is the cascade's
        assert_eq!(t.match_counts(), [2 * 37, 4], "frames 4 to 40 by the cascade");
    }

    /// With identical features the cascade has no preference among the detections inside a
    /// gate, and in the middle frames both are inside both; but a track that takes the other
    /// person's box there keeps its own velocity, so the next frames' gates sort them out again:
    /// geometry alone keeps the ids through a straight crossing (no swap).
    #[test]
    fn identical_features_keep_identities_through_a_crossing_by_the_motion_model() {
        let mut t = DeepSortTracker::new(with_features(2));
        check_crossing(&crossing(&mut t, [1.0, 0.0, 1.0, 0.0]));
    }

    /// A bounce: two people walk towards each other at 15 px/frame, 10 px apart in height,
    /// meet at frame 10 (x = 250) and walk back. Each track's constant-velocity prediction goes
    /// straight on, onto the other person; its own person, turning back, is 30 px behind the
    /// prediction, outside the Mahalanobis gate. Returns (id, on person A's side, frame) per row.
    fn bounce(t: &mut DeepSortTracker, speed: f64, features: [f32; 4]) -> Vec<(u32, bool, u32)> {
        let mut rows = Vec::new();
        for f in 1..=20u32 {
            let s = speed * f64::from(10 - (10 - f as i32).abs());
            let dets = [det(f, 250.0 - 10.0 * speed + s, 0.0, None), det(f, 250.0 + 10.0 * speed - s, 10.0, None)];
            for r in t.update_with_features(f, &dets, &features) {
                // A is left of the meeting point all the time, B right of it
                rows.push((r.id, r.bbox.x < 250.0, f));
            }
        }
        rows
    }

    /// Ids through a bounce: track 1 on A before the meeting, and `after_is_a(id)` after it.
    fn check_bounce(rows: &[(u32, bool, u32)], after_is_a: impl Fn(u32) -> bool) {
        for &(id, on_a, f) in rows.iter().filter(|r| r.2 < 9) {
            assert_eq!(on_a, id == 1, "frame {f}: {rows:?}");
        }
        let late: Vec<_> = rows.iter().filter(|r| r.2 >= 12).collect();
        assert!(late.len() >= 2 * 9, "both tracked after the bounce: {rows:?}");
        for &&(id, on_a, f) in &late {
            assert_eq!(on_a, after_is_a(id), "frame {f}: {rows:?}");
        }
    }

    /// Identical features: the cascade cannot tell the two apart, the gate decides, and it lets
    /// each track take only the detection straight ahead. The ids swap between the people (and
    /// stay with the straight paths), as the motion model says.
    #[test]
    fn identical_features_follow_the_motion_model_through_a_bounce() {
        let mut t = DeepSortTracker::new(with_features(2));
        check_bounce(&bounce(&mut t, 15.0, [1.0, 0.0, 1.0, 0.0]), |id| id == 2);
        // IOU matches only while the two were tentative (frames 2 and 3); the rest is the cascade
        assert_eq!(t.match_counts()[1], 4, "{:?}", t.match_counts());
    }

    /// Distinct features do not save the bounce either: each person's own detection is outside
    /// the gate, the other's fails the cosine threshold, so the cascade matches nothing and the
    /// IOU step — which, in Deep SORT, has no appearance gate — pairs each track with the box
    /// straight ahead. From then on each gallery holds the other person's feature. (The ViBe
    /// tracker's stage 2 is gated by appearance.)
    #[test]
    fn distinct_features_still_swap_in_a_bounce_through_the_iou_step() {
        let mut t = DeepSortTracker::new(with_features(2));
        check_bounce(&bounce(&mut t, 15.0, [1.0, 0.0, 0.0, 1.0]), |id| id == 2);
        // the two tentative frames, then the bounce frame through the IOU step
        assert_eq!(t.match_counts()[1], 6, "{:?}", t.match_counts());
    }

    /// Two people stand side by side, 25 px apart, vanish for two frames (an occlusion) and
    /// come back having swapped places. The motion model says each stayed put; only appearance
    /// tells: with distinct features the cascade gives each track its person back (both
    /// detections are inside both gates, so this is the cosine cost's decision alone).
    #[test]
    fn distinct_features_follow_people_who_swap_places_while_unseen() {
        let mut t = DeepSortTracker::new(with_features(2));
        let (a, b) = ([1.0, 0.0], [0.0, 1.0]);
        // A's detection first until the swap (so track 1 is A), B's first after it (so that the
        // solver's order alone would give B to track 1)
        let frame = |t: &mut DeepSortTracker, f: u32, xa: f64, xb: f64| {
            let (dets, features) = if f <= 10 {
                ([det(f, xa, 0.0, None), det(f, xb, 0.0, None)], [a, b].concat())
            } else {
                ([det(f, xb, 0.0, None), det(f, xa, 0.0, None)], [b, a].concat())
            };
            t.update_with_features(f, &dets, &features).iter().map(|r| (r.id, r.bbox.x)).collect::<Vec<_>>()
        };
        for f in 1..=10 {
            frame(&mut t, f, 100.0, 125.0);
        }
        t.update(11, &[]);
        t.update(12, &[]);
        // the premise: each track's gate holds both detections
        for tr in &t.tracks {
            let mut kf = tr.kf;
            kf.predict(&noise(&t.config, kf.position()[3]));
            for x in [100.0, 125.0] {
                let m = kf.mahalanobis_sq(&to_xyah(&BBox::new(x, 0.0, 40.0, 100.0)).unwrap(), &noise(&t.config, 100.0));
                assert!(m < CHI2_95_4DOF, "track {} to x = {x}: {m}", tr.id);
            }
        }
        let cascade_before = t.match_counts()[0];
        for f in 13..=20 {
            let mut rows = frame(&mut t, f, 125.0, 100.0);
            rows.sort_by_key(|r| r.0);
            assert_eq!(rows.len(), 2, "frame {f}: {rows:?}");
            assert!(rows[0].1 > 112.5 && rows[1].1 < 112.5, "frame {f}: track 1 should be on A, now right: {rows:?}");
        }
        assert_eq!(t.match_counts()[0] - cascade_before, 16, "every match by the cascade");
    }

    #[test]
    fn no_panic_on_odd_input() {
        let mut t = DeepSortTracker::new(DeepSortConfig { capacity: 1, feature_dim: 3, ..DeepSortConfig::default() });
        let weird = [
            Detection { frame: 1, bbox: BBox::new(0.0, 0.0, 0.0, 0.0), score: 0.5, class: None, ground: None },
            Detection {
                frame: 1,
                bbox: BBox::new(f64::NAN, 0.0, 1.0, 1.0),
                score: f64::NAN,
                class: None,
                ground: None,
            },
            Detection { frame: 1, bbox: BBox::new(0.0, 0.0, -5.0, 10.0), score: 0.5, class: None, ground: None },
            det(1, 0.0, 0.0, None),
            det(1, 0.0, 0.0, None),
        ];
        for f in 1..=40 {
            t.update(f, &weird);
            t.update_with_features(f, &weird, &[0.0; 15]);
            t.update_with_features(f, &weird, &[1.0; 7]);
            t.update_with_features(f, &weird, &[f32::NAN; 15]);
        }
        let mut t =
            DeepSortTracker::new(DeepSortConfig { feature_budget: 0, feature_dim: 2, ..DeepSortConfig::default() });
        for f in 1..=10 {
            t.update_with_features(f, &[det(f, 0.0, 0.0, None)], &[1.0, 0.0]);
        }
    }
}
