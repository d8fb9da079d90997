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
use super::sort::{predict_box, INITIAL, NOISE};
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

/// Observations a track keeps for the momentum's look-back (ages `age − delta_t ..= age`).
const KEPT: usize = 8;

/// One OC-SORT track.
#[derive(Debug, Clone, Copy)]
struct OcTrack {
    id: u32,
    class: Option<RoadUserClass>,
    kf: ConstantVelocity<4>,
    predicted: BBox,
    time_since_update: u32,
    hit_streak: u32,
    /// Predictions made so far (`KalmanBoxTracker.age`).
    age: u32,
    /// The last observations with the age they were made at, newest last.
    observed: [(u32, BBox); KEPT],
    n_observed: usize,
    /// The filter just after the last observation (the re-update's start).
    at_last: ConstantVelocity<4>,
    /// The direction of motion between observations (unit (dx, dy) of the centres), if known.
    direction: Option<[f64; 2]>,
}

impl OcTrack {
    fn last(&self) -> BBox {
        self.observed[self.n_observed - 1].1
    }

    /// `k_previous_obs`: the observation made `delta_t` predictions ago, else the nearest later
    /// one within that span, else the last one.
    fn previous(&self, delta_t: u32) -> BBox {
        for back in (1..=delta_t).rev() {
            let Some(want) = self.age.checked_sub(back) else { continue };
            if let Some(&(_, b)) = self.observed[..self.n_observed].iter().find(|(a, _)| *a == want) {
                return b;
            }
        }
        self.last()
    }

    fn observe(&mut self, bbox: &BBox, delta_t: u32) {
        let previous = self.previous(delta_t);
        self.direction = direction(&previous, bbox);
        if self.n_observed == KEPT {
            self.observed.copy_within(1.., 0);
            self.n_observed -= 1;
        }
        self.observed[self.n_observed] = (self.age, *bbox);
        self.n_observed += 1;
    }
}

/// The unit direction from `a`'s centre to `b`'s (`speed_direction`), `None` when they coincide.
fn direction(a: &BBox, b: &BBox) -> Option<[f64; 2]> {
    let (p, q) = (a.centre(), b.centre());
    let (dx, dy) = (q.u - p.u, q.v - p.v);
    let n = dx.hypot(dy);
    (n > 1e-9 && n.is_finite()).then(|| [dx / n, dy / n])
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
            out: Vec::with_capacity(n),
        }
    }

    /// Track `r` took detection box `bbox`: the re-update over a gap, or one update.
    fn apply(&mut self, r: usize, bbox: &BBox) {
        let delta_t = self.config.delta_t;
        let t = &mut self.tracks[r];
        let z = to_centre_area_aspect(bbox);
        if t.time_since_update > 1 && t.n_observed > 0 {
            // roll back to the last observation, then one virtual observation per frame along the
            // straight line (centre, width, height) to this one
            let steps = t.time_since_update;
            let (a, b) = (cwh(&t.last()), cwh(bbox));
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
        t.observe(bbox, delta_t);
    }
}

/// SORT's guard: an area about to go negative stops its velocity.
fn guard_area(kf: &mut ConstantVelocity<4>) {
    if kf.position()[2] + kf.velocity()[2] <= 0.0 {
        kf.stop(2);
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
            t.age = t.age.saturating_add(1);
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

        // first association: IoU with the predictions plus the momentum term
        {
            let (tracks, dets) = (&self.tracks, &self.dets);
            self.cost.fill(tracks.len(), dets.len(), |r, k| {
                let (t, d) = (&tracks[r], &detections[dets[k]]);
                if t.class != d.class {
                    return f64::INFINITY;
                }
                let iou = t.predicted.iou(&d.bbox);
                let momentum = match (t.direction, direction(&t.previous(c.delta_t), &d.bbox)) {
                    (Some(v), Some(w)) if t.n_observed > 0 => {
                        let cos = (v[0] * w[0] + v[1] * w[1]).clamp(-1.0, 1.0);
                        (std::f64::consts::FRAC_PI_2 - cos.acos().abs()) / std::f64::consts::PI * c.inertia * d.score
                    }
                    _ => 0.0,
                };
                let iou = if iou.is_finite() { iou } else { 0.0 };
                // every same-class pair allowed (ocsort.py's dense assignment); shifted to ≥ 0
                2.0 - iou - momentum
            });
        }
        let one_to_one = {
            // ocsort.py's shortcut: the IoU > threshold pairs already one-to-one
            let (tracks, dets) = (&self.tracks, &self.dets);
            let above = |r: usize, k: usize| {
                tracks[r].class == detections[dets[k]].class
                    && tracks[r].predicted.iou(&detections[dets[k]].bbox) > c.iou_threshold
            };
            let rows_ok = (0..tracks.len()).all(|r| (0..dets.len()).filter(|&k| above(r, k)).count() <= 1);
            let cols_ok = (0..dets.len()).all(|k| (0..tracks.len()).filter(|&r| above(r, k)).count() <= 1);
            rows_ok && cols_ok
        };
        self.rows.clear();
        self.cols.clear();
        if one_to_one {
            for r in 0..self.tracks.len() {
                for k in 0..self.dets.len() {
                    let d = &detections[self.dets[k]];
                    if self.tracks[r].class == d.class && self.tracks[r].predicted.iou(&d.bbox) > c.iou_threshold {
                        self.rows.push(r);
                        self.cols.push(k);
                    }
                }
            }
        } else {
            for &(r, k) in self.assigner.hungarian(&self.cost, f64::INFINITY) {
                if self.tracks[r].predicted.iou(&detections[self.dets[k]].bbox) >= c.iou_threshold {
                    self.rows.push(r);
                    self.cols.push(k);
                }
            }
        }
        for i in 0..self.rows.len() {
            let (r, d) = (self.rows[i], self.dets[self.cols[i]]);
            self.track_matched[r] = true;
            self.det_matched[d] = true;
            self.apply(r, &detections[d].bbox);
        }

        // recovery: what is left, by IoU against the tracks' last observations
        self.rows.clear();
        self.rows.extend((0..self.tracks.len()).filter(|&r| !self.track_matched[r] && self.tracks[r].n_observed > 0));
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
                let iou = t.last().iou(&d.bbox);
                let iou = if iou.is_finite() { iou } else { 0.0 };
                best = best.max(iou);
                1.0 - iou
            });
            if best > c.iou_threshold {
                let pairs: Vec<(usize, usize)> = self
                    .assigner
                    .hungarian(&self.cost, f64::INFINITY)
                    .iter()
                    .filter(|&&(i, j)| self.cost.get(i, j) <= 1.0 - c.iou_threshold)
                    .map(|&(i, j)| (self.rows[i], self.cols[j]))
                    .collect();
                for (r, d) in pairs {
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
            let mut observed = [(0, det.bbox); KEPT];
            observed[0] = (0, det.bbox);
            self.tracks.push(OcTrack {
                id: self.next_id,
                class: det.class,
                kf,
                predicted: det.bbox,
                time_since_update: 0,
                hit_streak: 0,
                age: 0,
                observed,
                n_observed: 1,
                at_last: kf,
                direction: None,
            });
            self.next_id = self.next_id.wrapping_add(1).max(1);
        }
        let (min_hits, frame_count) = (c.min_hits, self.frame_count);
        for t in &self.tracks {
            if t.time_since_update < 1 && (t.hit_streak >= min_hits || frame_count <= min_hits) {
                // the observation-centric output: the last observed box
                self.out.push(Track { id: t.id, frame, class: t.class, bbox: t.last(), ground: None, velocity: None });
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
