//! Baseline: SORT (Bewley et al. 2016) as `abewley/sort` runs it, in image space — a Kalman
//! filter on (centre, area, aspect), IOU against the predicted boxes, the Hungarian algorithm,
//! and its `max_age` / `min_hits` lifecycle.

use super::assign::{Assigner, CostMatrix};
use super::boxes::{from_centre_area_aspect, iou_cost, to_centre_area_aspect};
use super::kalman::{AxisNoise, ConstantVelocity};
use super::FrameTracker;
use vibe_shared::{BBox, Detection, RoadUserClass, Track};

/// SORT's parameters; the defaults are those of `sort.py`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SortConfig {
    /// Frames a track survives without a match (default 1).
    pub max_age: u32,
    /// Consecutive matches before a track is reported (default 3; every match is reported in
    /// the first `min_hits` frames of a sequence, as in `sort.py`).
    pub min_hits: u32,
    /// Minimum IoU of a match (default 0.3).
    pub iou_threshold: f64,
    /// Tracks and detections per frame the buffers are sized for (more grows them once).
    pub capacity: usize,
}

impl Default for SortConfig {
    fn default() -> Self {
        Self { max_age: 1, min_hits: 3, iou_threshold: 0.3, capacity: 64 }
    }
}

/// SORT's noise (filterpy's matrices after `sort.py` scales them), per axis u, v, s, r.
pub(super) const NOISE: [AxisNoise; 4] = [
    AxisNoise { position: 1.0, velocity: 0.01, measurement: 1.0 },
    AxisNoise { position: 1.0, velocity: 0.01, measurement: 1.0 },
    AxisNoise { position: 1.0, velocity: 0.0001, measurement: 10.0 },
    AxisNoise { position: 1.0, velocity: 0.0, measurement: 10.0 },
];

/// SORT's initial covariance (position, velocity) per axis; the aspect has no velocity.
pub(super) const INITIAL: [(f64, f64); 4] = [(10.0, 1e4), (10.0, 1e4), (10.0, 1e4), (10.0, 0.0)];

/// One SORT track (`KalmanBoxTracker`).
#[derive(Debug, Clone, Copy)]
struct SortTrack {
    id: u32,
    class: Option<RoadUserClass>,
    kf: ConstantVelocity<4>,
    /// The predicted box of this frame.
    predicted: BBox,
    time_since_update: u32,
    hit_streak: u32,
}

/// The SORT tracker.
#[derive(Debug, Clone)]
pub struct SortTracker {
    config: SortConfig,
    tracks: Vec<SortTrack>,
    frame_count: u32,
    next_id: u32,
    cost: CostMatrix,
    assigner: Assigner,
    det_matched: Vec<bool>,
    track_matched: Vec<bool>,
    out: Vec<Track>,
}

impl SortTracker {
    /// A tracker with `config`, buffers sized for `config.capacity` objects.
    pub fn new(config: SortConfig) -> Self {
        let n = config.capacity.max(1);
        Self {
            config,
            tracks: Vec::with_capacity(n),
            frame_count: 0,
            next_id: 1,
            cost: CostMatrix::with_capacity(n, n),
            assigner: Assigner::with_capacity(n),
            det_matched: Vec::with_capacity(n),
            track_matched: Vec::with_capacity(n),
            out: Vec::with_capacity(n),
        }
    }
}

impl FrameTracker for SortTracker {
    /// No tracker left, and past sort.py's first `min_hits` frames (in which every track is
    /// reported at once): the frame count matters no more.
    fn idle(&self) -> bool {
        self.tracks.is_empty() && self.frame_count > self.config.min_hits
    }

    fn update(&mut self, frame: u32, detections: &[Detection]) -> &[Track] {
        self.frame_count = self.frame_count.saturating_add(1);
        self.out.clear();
        // predict; drop tracks whose state no longer is a box (sort.py drops NaN predictions)
        self.tracks.retain_mut(|t| match predict_box(&mut t.kf, &mut t.time_since_update, &mut t.hit_streak) {
            Some(b) => {
                t.predicted = b;
                true
            }
            None => false,
        });

        let threshold = self.config.iou_threshold;
        let tracks = &self.tracks;
        self.cost.fill(tracks.len(), detections.len(), |r, c| {
            if tracks[r].class == detections[c].class {
                iou_cost(&tracks[r].predicted, &detections[c].bbox)
            } else {
                f64::INFINITY
            }
        });
        self.det_matched.clear();
        self.det_matched.resize(detections.len(), false);
        self.track_matched.clear();
        self.track_matched.resize(self.tracks.len(), false);
        // sort.py's shortcut: when the IoU > threshold pairs already are one-to-one, take them
        // as they are; otherwise the Hungarian algorithm on −IoU. Matches below the threshold
        // are then dropped either way.
        let pairs = match unique_pairs(&self.cost, 1.0 - threshold, &mut self.track_matched, &mut self.det_matched) {
            true => None,
            false => Some(self.assigner.hungarian(&self.cost, f64::INFINITY)),
        };
        if let Some(pairs) = pairs {
            self.track_matched.iter_mut().for_each(|m| *m = false);
            self.det_matched.iter_mut().for_each(|m| *m = false);
            for &(r, c) in pairs {
                if self.cost.get(r, c) <= 1.0 - threshold {
                    self.track_matched[r] = true;
                    self.det_matched[c] = true;
                    update_track(&mut self.tracks[r], &detections[c].bbox);
                }
            }
        } else {
            // the unique pairs: each matched track has exactly one partner
            for r in 0..self.tracks.len() {
                if self.track_matched[r] {
                    if let Some(c) = (0..detections.len()).find(|&c| self.cost.get(r, c) < 1.0 - threshold) {
                        update_track(&mut self.tracks[r], &detections[c].bbox);
                    }
                }
            }
        }

        for (d, &matched) in detections.iter().zip(&self.det_matched) {
            if !matched {
                self.tracks.push(SortTrack {
                    id: self.next_id,
                    class: d.class,
                    kf: ConstantVelocity::new(to_centre_area_aspect(&d.bbox), INITIAL),
                    predicted: d.bbox,
                    time_since_update: 0,
                    hit_streak: 0,
                });
                self.next_id = self.next_id.wrapping_add(1).max(1);
            }
        }
        let (min_hits, frame_count) = (self.config.min_hits, self.frame_count);
        for t in &self.tracks {
            if t.time_since_update < 1 && (t.hit_streak >= min_hits || frame_count <= min_hits) {
                if let Some(bbox) = from_centre_area_aspect(t.kf.position()) {
                    self.out.push(Track::in_image(t.id, frame, t.class, bbox));
                }
            }
        }
        let max_age = self.config.max_age;
        self.tracks.retain(|t| t.time_since_update <= max_age);
        &self.out
    }
}

/// `KalmanBoxTracker.predict`: an area about to go negative stops its velocity, one prediction,
/// the streak reset after a miss and the miss counter; the predicted box, `None` once the state
/// is no box at all (SORT and OC-SORT then drop the track).
pub(super) fn predict_box(
    kf: &mut ConstantVelocity<4>,
    time_since_update: &mut u32,
    hit_streak: &mut u32,
) -> Option<BBox> {
    guard_area(kf);
    kf.predict(&NOISE);
    if *time_since_update > 0 {
        *hit_streak = 0;
    }
    *time_since_update = time_since_update.saturating_add(1);
    from_centre_area_aspect(kf.position())
}

/// SORT's guard before a prediction: an area about to go negative stops its velocity.
pub(super) fn guard_area(kf: &mut ConstantVelocity<4>) {
    if kf.position()[2] + kf.velocity()[2] <= 0.0 {
        kf.stop(2);
    }
}

/// A matched track: the filter takes the box and the counters move (`KalmanBoxTracker.update`).
fn update_track(t: &mut SortTrack, bbox: &BBox) {
    t.time_since_update = 0;
    t.hit_streak = t.hit_streak.saturating_add(1);
    t.kf.update(to_centre_area_aspect(bbox), &NOISE);
}

/// Whether the pairs with cost strictly below `limit` form a one-to-one matching; if so marks
/// their rows and columns.
pub(super) fn unique_pairs(cost: &CostMatrix, limit: f64, rows: &mut [bool], cols: &mut [bool]) -> bool {
    for r in 0..cost.rows() {
        for c in 0..cost.cols() {
            if cost.get(r, c) < limit {
                if rows[r] || cols[c] {
                    rows.iter_mut().for_each(|m| *m = false);
                    cols.iter_mut().for_each(|m| *m = false);
                    return false;
                }
                rows[r] = true;
                cols[c] = true;
            }
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(frame: u32, x: f64) -> Detection {
        Detection { frame, bbox: BBox::new(x, 10.0, 20.0, 40.0), score: 1.0, class: None, ground: None }
    }

    #[test]
    fn one_moving_box_keeps_one_id_and_min_hits_hold_back_new_tracks() {
        let mut sort = SortTracker::new(SortConfig::default());
        for f in 1..=10 {
            let out = sort.update(f, &[det(f, 2.0 * f as f64)]);
            assert_eq!(out.len(), 1, "frame {f}");
            assert_eq!(out[0].id, 1);
        }
        // a new object after the first min_hits frames is reported from its fourth match on
        let mut reported = Vec::new();
        for f in 11..=16 {
            let out = sort.update(f, &[det(f, 2.0 * f as f64), det(f, 300.0)]);
            reported.push(out.iter().any(|t| t.id == 2));
        }
        assert_eq!(reported, [false, false, false, true, true, true]);
    }

    #[test]
    fn a_track_dies_after_max_age_misses() {
        let mut sort = SortTracker::new(SortConfig::default());
        for f in 1..=5 {
            sort.update(f, &[det(f, 0.0)]);
        }
        sort.update(6, &[]);
        assert_eq!(sort.tracks.len(), 1);
        sort.update(7, &[]);
        assert!(sort.tracks.is_empty());
    }
}
