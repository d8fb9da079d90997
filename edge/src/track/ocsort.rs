//! Baseline: OC-SORT (Cao et al. 2023, "Observation-Centric SORT"), as its repository's
//! `ocsort.py` runs it with its defaults — SORT's filter and lifecycle plus three
//! observation-centric pieces:
//!
//! - **re-update** (ORU): a track re-found after a gap has its filter rolled back to its last
//!   observation and re-run along a straight line (centre, width, height interpolated) to the new
//!   one, one virtual observation per frame;
//! - **momentum** (OCM): the first association's cost adds, to the IoU, how well the direction from
//!   the track's observation `delta_t` frames back to a detection agrees with the track's own
//!   observed direction of motion (weighted by `inertia` and the detection's score);
//! - **recovery** (OCR): detections and tracks left over are matched a second time by IoU against
//!   the tracks' *last observations* rather than their predictions;
//!
//! and it reports a track's last observed box. Detections at or below `det_thresh` are dropped.

use super::assign::{Assigner, CostMatrix};
use super::boxes::to_centre_area_aspect;
use super::kalman::ConstantVelocity;
use super::sort::{guard_area, predict_box, unique_pairs, INITIAL, NOISE};
use super::FrameTracker;
use vibe_shared::{BBox, Detection, RoadUserClass, Track};

/// OC-SORT's parameters; the defaults are `ocsort.py`'s (with the MOT17 scripts' `det_thresh`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OcSortConfig {
    /// Detections scoring at or below this are not tracked (default 0.6).
    pub det_thresh: f64,
    /// Frames a track survives without a match (default 30).
    pub max_age: u32,
    /// Consecutive matches before a track is reported (default 3; every match in the first
    /// `min_hits` frames, as in SORT).
    pub min_hits: u32,
    /// Minimum IoU of a match (default 0.3).
    pub iou_threshold: f64,
    /// How many frames back the momentum's direction is taken from (default 3).
    pub delta_t: u32,
    /// Weight of the momentum term (default 0.2).
    pub inertia: f64,
    /// Tracks and detections per frame the buffers are sized for (more grows them once).
    pub capacity: usize,
}

impl Default for OcSortConfig {
    fn default() -> Self {
        Self { det_thresh: 0.6, max_age: 30, min_hits: 3, iou_threshold: 0.3, delta_t: 3, inertia: 0.2, capacity: 64 }
    }
}

/// Observations a track keeps for the momentum's look-back (enough for `delta_t` up to 7).
const KEPT: usize = 8;

/// A track's last observations with its age (predictions made, `KalmanBoxTracker.age`) at each,
/// newest last: OC-SORT's `observations`, bounded. ViBe's momentum keeps its positions in one.
#[derive(Debug, Clone, Copy)]
pub(super) struct Trail<T> {
    obs: [(u32, T); KEPT],
    n: usize,
    age: u32,
}

impl<T: Copy> Trail<T> {
    /// A track born with the observation `first`.
    pub(super) fn new(first: T) -> Self {
        Self { obs: [(0, first); KEPT], n: 1, age: 0 }
    }

    /// One prediction made.
    pub(super) fn predicted(&mut self) {
        self.age = self.age.saturating_add(1);
    }

    /// The last observation.
    pub(super) fn last(&self) -> T {
        self.obs[self.n - 1].1
    }

    /// Predictions made since the last observation.
    pub(super) fn since_last(&self) -> u32 {
        self.age.saturating_sub(self.obs[self.n - 1].0)
    }

    /// `k_previous_obs`: the observation made `delta_t` predictions ago, else the nearest later
    /// one within that span, else the last one.
    pub(super) fn previous(&self, delta_t: u32) -> T {
        for back in (1..=delta_t).rev() {
            let Some(want) = self.age.checked_sub(back) else { continue };
            if let Some(&(_, x)) = self.obs[..self.n].iter().find(|(a, _)| *a == want) {
                return x;
            }
        }
        self.last()
    }

    /// An observation now.
    pub(super) fn push(&mut self, x: T) {
        if self.n == KEPT {
            self.obs.copy_within(1.., 0);
            self.n -= 1;
        }
        self.obs[self.n] = (self.age, x);
        self.n += 1;
    }

    /// Every observation moved by `f` (camera-motion compensation).
    pub(super) fn map(&mut self, f: impl Fn(T) -> T) {
        for o in &mut self.obs[..self.n] {
            o.1 = f(o.1);
        }
    }
}

/// The unit vector from `a` to `b` (`speed_direction`), `None` when they coincide.
pub(super) fn direction(a: [f64; 2], b: [f64; 2]) -> Option<[f64; 2]> {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let n = dx.hypot(dy);
    (n > 1e-9 && n.is_finite()).then(|| [dx / n, dy / n])
}

/// The momentum's agreement of two unit directions: (π/2 − angle) / π, from ½ (the same) to −½
/// (opposite).
pub(super) fn agreement(v: [f64; 2], w: [f64; 2]) -> f64 {
    let cos = (v[0] * w[0] + v[1] * w[1]).clamp(-1.0, 1.0);
    (std::f64::consts::FRAC_PI_2 - cos.acos()) / std::f64::consts::PI
}

/// A box's centre.
fn centre(b: &BBox) -> [f64; 2] {
    let c = b.centre();
    [c.u, c.v]
}

/// One OC-SORT track.
#[derive(Debug, Clone, Copy)]
struct OcTrack {
    id: u32,
    class: Option<RoadUserClass>,
    kf: ConstantVelocity<4>,
    predicted: BBox,
    time_since_update: u32,
    hit_streak: u32,
    /// Its observed boxes.
    trail: Trail<BBox>,
    /// The filter just after the last observation (the re-update's start).
    at_last: ConstantVelocity<4>,
    /// The direction of motion between observations (unit (dx, dy) of the centres), if known.
    direction: Option<[f64; 2]>,
}

/// Centre, width, height of a box.
fn cwh(b: &BBox) -> [f64; 4] {
    let c = b.centre();
    [c.u, c.v, b.w, b.h]
}

/// The OC-SORT tracker.
#[derive(Debug, Clone)]
pub struct OcSortTracker {
    config: OcSortConfig,
    tracks: Vec<OcTrack>,
    frame_count: u32,
    next_id: u32,
    cost: CostMatrix,
    assigner: Assigner,
    dets: Vec<usize>,
    det_matched: Vec<bool>,
    track_matched: Vec<bool>,
    rows: Vec<usize>,
    cols: Vec<usize>,
    /// The first association's column marks (SORT's one-to-one shortcut).
    col_marks: Vec<bool>,
    /// A round's matched (track, detection) pairs.
    pairs: Vec<(usize, usize)>,
    out: Vec<Track>,
}

impl OcSortTracker {
    /// A tracker with `config`, buffers sized for `config.capacity` objects.
    pub fn new(config: OcSortConfig) -> Self {
        let n = config.capacity.max(1);
        Self {
            config,
            tracks: Vec::with_capacity(n),
            frame_count: 0,
            next_id: 1,
            cost: CostMatrix::with_capacity(n, n),
            assigner: Assigner::with_capacity(n),
            dets: Vec::with_capacity(n),
            det_matched: Vec::with_capacity(n),
            track_matched: Vec::with_capacity(n),
            rows: Vec::with_capacity(n),
            cols: Vec::with_capacity(n),
            col_marks: Vec::with_capacity(n),
            pairs: Vec::with_capacity(n),
            out: Vec::with_capacity(n),
        }
    }

    /// Track `r` took detection box `bbox`: the re-update over a gap, or one update.
    fn apply(&mut self, r: usize, bbox: &BBox) {
        let delta_t = self.config.delta_t;
        let t = &mut self.tracks[r];
        let z = to_centre_area_aspect(bbox);
        if t.time_since_update > 1 {
            // roll back to the last observation, then one virtual observation per frame along the
            // straight line (centre, width, height) to this one
            let steps = t.time_since_update;
            let (a, b) = (cwh(&t.trail.last()), cwh(bbox));
            t.kf = t.at_last;
            for k in 1..=steps {
                let f = f64::from(k) / f64::from(steps);
                let [u, v, w, h] = [0, 1, 2, 3].map(|i| a[i] + f * (b[i] - a[i]));
                guard_area(&mut t.kf);
                t.kf.predict(&NOISE);
                t.kf.update([u, v, w * h, w / h], &NOISE);
            }
        } else {
            t.kf.update(z, &NOISE);
        }
        t.at_last = t.kf;
        t.time_since_update = 0;
        t.hit_streak = t.hit_streak.saturating_add(1);
        t.direction = direction(centre(&t.trail.previous(delta_t)), centre(bbox));
        t.trail.push(*bbox);
    }
}

impl FrameTracker for OcSortTracker {
    fn idle(&self) -> bool {
        self.tracks.is_empty() && self.frame_count > self.config.min_hits
    }

    fn update(&mut self, frame: u32, detections: &[Detection]) -> &[Track] {
        let c = self.config;
        self.frame_count = self.frame_count.saturating_add(1);
        self.out.clear();
        // SORT's prediction (OC-SORT keeps SORT's `KalmanBoxTracker` matrices), plus the age
        self.tracks.retain_mut(|t| {
            t.trail.predicted();
            match predict_box(&mut t.kf, &mut t.time_since_update, &mut t.hit_streak) {
                Some(b) => {
                    t.predicted = b;
                    true
                }
                None => false,
            }
        });
        // the detections tracked: above det_thresh (a NaN score is not)
        self.dets.clear();
        self.dets.extend((0..detections.len()).filter(|&d| detections[d].score > c.det_thresh));
        self.det_matched.clear();
        self.det_matched.resize(detections.len(), false);
        self.track_matched.clear();
        self.track_matched.resize(self.tracks.len(), false);

        // first association. ocsort.py's shortcut: when the IoU > threshold pairs already are
        // one-to-one, they are taken as they are (SORT's rule); otherwise the dense assignment of
        // IoU with the predictions plus the momentum term, pairs below the threshold dropped
        let limit = 1.0 - c.iou_threshold;
        {
            let (tracks, dets) = (&self.tracks, &self.dets);
            self.cost.fill(tracks.len(), dets.len(), |r, k| {
                let (t, d) = (&tracks[r], &detections[dets[k]]);
                if t.class == d.class {
                    1.0 - t.predicted.iou(&d.bbox)
                } else {
                    f64::INFINITY
                }
            });
        }
        self.col_marks.clear();
        self.col_marks.resize(self.dets.len(), false);
        self.pairs.clear();
        if unique_pairs(&self.cost, limit, &mut self.track_matched, &mut self.col_marks) {
            for r in 0..self.tracks.len() {
                if self.track_matched[r] {
                    self.pairs.extend((0..self.dets.len()).find(|&k| self.cost.get(r, k) < limit).map(|k| (r, k)));
                }
            }
        } else {
            let (tracks, dets) = (&self.tracks, &self.dets);
            self.cost.fill(tracks.len(), dets.len(), |r, k| {
                let (t, d) = (&tracks[r], &detections[dets[k]]);
                if t.class != d.class {
                    return f64::INFINITY;
                }
                let iou = t.predicted.iou(&d.bbox);
                let iou = if iou.is_finite() { iou } else { 0.0 };
                let momentum = match (t.direction, direction(centre(&t.trail.previous(c.delta_t)), centre(&d.bbox))) {
                    (Some(v), Some(w)) => agreement(v, w) * c.inertia * d.score,
                    _ => 0.0,
                };
                // every same-class pair allowed (ocsort.py's dense assignment); shifted to ≥ 0
                2.0 - iou - momentum
            });
            let (tracks, dets, pairs) = (&self.tracks, &self.dets, &mut self.pairs);
            pairs.extend(
                self.assigner
                    .hungarian(&self.cost, f64::INFINITY)
                    .iter()
                    .filter(|&&(r, k)| tracks[r].predicted.iou(&detections[dets[k]].bbox) >= c.iou_threshold),
            );
        }
        for i in 0..self.pairs.len() {
            let (r, d) = (self.pairs[i].0, self.dets[self.pairs[i].1]);
            self.track_matched[r] = true;
            self.det_matched[d] = true;
            self.apply(r, &detections[d].bbox);
        }

        // recovery: what is left, by IoU against the tracks' last observations
        self.rows.clear();
        self.rows.extend((0..self.tracks.len()).filter(|&r| !self.track_matched[r]));
        self.cols.clear();
        self.cols.extend(self.dets.iter().copied().filter(|&d| !self.det_matched[d]));
        if !self.rows.is_empty() && !self.cols.is_empty() {
            let (tracks, rows, cols) = (&self.tracks, &self.rows, &self.cols);
            let mut best = 0.0f64;
            self.cost.fill(rows.len(), cols.len(), |i, j| {
                let (t, d) = (&tracks[rows[i]], &detections[cols[j]]);
                if t.class != d.class {
                    return f64::INFINITY;
                }
                let iou = t.trail.last().iou(&d.bbox);
                let iou = if iou.is_finite() { iou } else { 0.0 };
                best = best.max(iou);
                1.0 - iou
            });
            if best > c.iou_threshold {
                let (cost, rows, cols) = (&self.cost, &self.rows, &self.cols);
                self.pairs.clear();
                self.pairs.extend(
                    self.assigner
                        .hungarian(cost, f64::INFINITY)
                        .iter()
                        .filter(|&&(i, j)| cost.get(i, j) <= limit)
                        .map(|&(i, j)| (rows[i], cols[j])),
                );
                for i in 0..self.pairs.len() {
                    let (r, d) = self.pairs[i];
                    self.track_matched[r] = true;
                    self.det_matched[d] = true;
                    self.apply(r, &detections[d].bbox);
                }
            }
        }

        for &d in &self.dets {
            if self.det_matched[d] {
                continue;
            }
            let det = &detections[d];
            let kf = ConstantVelocity::new(to_centre_area_aspect(&det.bbox), INITIAL);
            self.tracks.push(OcTrack {
                id: self.next_id,
                class: det.class,
                kf,
                predicted: det.bbox,
                time_since_update: 0,
                hit_streak: 0,
                trail: Trail::new(det.bbox),
                at_last: kf,
                direction: None,
            });
            self.next_id = self.next_id.wrapping_add(1).max(1);
        }
        let (min_hits, frame_count) = (c.min_hits, self.frame_count);
        for t in &self.tracks {
            if t.time_since_update < 1 && (t.hit_streak >= min_hits || frame_count <= min_hits) {
                // the observation-centric output: the last observed box
                self.out.push(Track::in_image(t.id, frame, t.class, t.trail.last()));
            }
        }
        self.tracks.retain(|t| t.time_since_update <= c.max_age);
        &self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(frame: u32, x: f64, score: f64) -> Detection {
        Detection { frame, bbox: BBox::new(x, 10.0, 20.0, 40.0), score, class: None, ground: None }
    }

    #[test]
    fn keeps_one_id_through_a_gap_and_drops_low_scores() {
        let mut t = OcSortTracker::new(OcSortConfig::default());
        for f in 1..=10 {
            let out = t.update(f, &[det(f, 5.0 * f as f64, 0.9), det(f, 400.0, 0.5)]);
            assert_eq!(out.len(), 1, "frame {f}: the 0.5 detection is not tracked");
            assert_eq!(out[0].id, 1);
        }
        // unseen for 5 frames, then found on its line: the same track
        for f in 11..=15 {
            assert!(t.update(f, &[]).is_empty());
        }
        let mut ids = Vec::new();
        for f in 16..=20 {
            ids.extend(t.update(f, &[det(f, 5.0 * f as f64, 0.9)]).iter().map(|r| r.id));
        }
        assert_eq!(ids, [1, 1, 1], "re-found after the gap, reported again from its third match");
        // the re-update left a velocity of 5 px/frame, as observed
        assert!((t.tracks[0].kf.velocity()[0] - 5.0).abs() < 0.5, "{:?}", t.tracks[0].kf.velocity());
    }

    #[test]
    fn a_track_dies_after_max_age_misses() {
        let mut t = OcSortTracker::new(OcSortConfig { max_age: 2, ..OcSortConfig::default() });
        for f in 1..=5 {
            t.update(f, &[det(f, 0.0, 0.9)]);
        }
        for f in 6..=7 {
            t.update(f, &[]);
        }
        assert_eq!(t.tracks.len(), 1);
        t.update(8, &[]);
        assert!(t.tracks.is_empty());
    }
}
