//! Baseline: ByteTrack (Zhang et al., ECCV 2022), as `BYTETracker.update` of its reference
//! repository (`yolox/tracker/byte_tracker.py`) runs it with its MOT17 evaluation settings, in
//! image space.
//! The rule book (state, the five steps of a frame, output, differences from the reference) is
//! `docs/bytetrack.md`, included below.
#![doc = include_str!("../../../docs/bytetrack.md")]

use super::assign::{Assigner, CostMatrix};
use super::deepsort::{from_xyah, initial_variance, noise, to_xyah, DeepSortConfig};
use super::kalman::ConstantVelocity;
use super::FrameTracker;
use vibe_shared::{Detection, RoadUserClass, Track};

/// ByteTrack's parameters; the defaults are its MOT17 evaluation settings
/// (`tools/track.py`: `--track_thresh 0.6 --track_buffer 30 --match_thresh 0.8`, the
/// `aspect_ratio_thresh` 1.6 and `min_box_area` 10 of the demo and evaluation scripts).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ByteTrackConfig {
    /// Detections above this are high (default 0.6).
    pub track_thresh: f64,
    /// Detections above this and below `track_thresh` are low (default 0.1).
    pub low_thresh: f64,
    /// Cost limit of the first association (default 0.8).
    pub match_thresh: f64,
    /// Frames a lost track is kept at 30 fps (default 30).
    pub track_buffer: u32,
    /// The sequence's frame rate (default 30).
    pub frame_rate: f64,
    /// Reported boxes wider than this × their height are left out (default 1.6; infinity: none).
    pub aspect_ratio_thresh: f64,
    /// Reported boxes of this area (pixels²) or less are left out (default 10).
    pub min_box_area: f64,
    /// Tracks and detections per frame the buffers are sized for (more grows them once).
    pub capacity: usize,
}

impl Default for ByteTrackConfig {
    fn default() -> Self {
        Self {
            track_thresh: 0.6,
            low_thresh: 0.1,
            match_thresh: 0.8,
            track_buffer: 30,
            frame_rate: 30.0,
            aspect_ratio_thresh: 1.6,
            min_box_area: 10.0,
            capacity: 64,
        }
    }
}

impl ByteTrackConfig {
    /// Frames a lost track is kept (`BYTETracker.max_time_lost`).
    pub fn max_time_lost(&self) -> u32 {
        let rate = if self.frame_rate.is_finite() && self.frame_rate > 0.0 { self.frame_rate } else { 30.0 };
        (rate / 30.0 * f64::from(self.track_buffer)) as u32
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Tracked,
    Lost,
}

#[derive(Debug, Clone, Copy)]
struct ByteTrack {
    id: u32,
    class: Option<RoadUserClass>,
    kf: ConstantVelocity<4>,
    state: State,
    activated: bool,
    end_frame: u32,
    removed: bool,
}

/// The ByteTrack tracker.
#[derive(Debug, Clone)]
pub struct ByteTracker {
    config: ByteTrackConfig,
    kalman: DeepSortConfig,
    tracks: Vec<ByteTrack>,
    frame_id: u32,
    next_id: u32,
    measured: Vec<Option<[f64; 4]>>,
    det_free: Vec<bool>,
    matched: Vec<bool>,
    rows: Vec<usize>,
    cols: Vec<usize>,
    cost: CostMatrix,
    assigner: Assigner,
    out: Vec<Track>,
}

/// Which detections an association step takes.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Band {
    High,
    Low,
}

impl ByteTracker {
    /// A tracker with `config`, buffers sized for `config.capacity` objects.
    pub fn new(config: ByteTrackConfig) -> Self {
        let n = config.capacity.max(1);
        Self {
            config,
            kalman: DeepSortConfig::default(),
            tracks: Vec::with_capacity(n),
            frame_id: 0,
            next_id: 1,
            measured: Vec::with_capacity(n),
            det_free: Vec::with_capacity(n),
            matched: Vec::with_capacity(n),
            rows: Vec::with_capacity(n),
            cols: Vec::with_capacity(n),
            cost: CostMatrix::with_capacity(2 * n, 2 * n),
            assigner: Assigner::with_capacity(2 * n),
            out: Vec::with_capacity(n),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ByteTrackConfig {
        &self.config
    }

    fn band(&self, d: &Detection) -> Option<Band> {
        if d.score > self.config.track_thresh {
            Some(Band::High)
        } else if d.score > self.config.low_thresh {
            Some(Band::Low)
        } else {
            None
        }
    }

    /// One association step: the tracks in `rows` against the free detections of `band`, with
    /// the cost 1 − IoU (times the score when `fuse`) and lapjv's `limit`; matched tracks are
    /// updated (a lost one re-activated) and marked in `matched`.
    fn associate(&mut self, frame: u32, detections: &[Detection], band: Band, fuse: bool, limit: f64) {
        self.cols.clear();
        for (d, det) in detections.iter().enumerate() {
            if self.det_free[d] && self.band(det) == Some(band) {
                self.cols.push(d);
            }
        }
        let (n, m) = (self.rows.len(), self.cols.len());
        if n == 0 || m == 0 {
            return;
        }
        // lapjv with extend_cost and cost_limit: a square (n + m) matrix whose dummy entries
        // cost limit / 2, so a pair is taken only when it is cheaper than leaving both free
        let (tracks, rows, cols, measured) = (&self.tracks, &self.rows, &self.cols, &self.measured);
        let half = 0.5 * limit;
        self.cost.fill(n + m, m + n, |r, c| match (r < n, c < m) {
            (true, true) => {
                let (t, d) = (&tracks[rows[r]], cols[c]);
                let Some(b) = from_xyah(t.kf.position()) else { return 1e5 };
                if measured[d].is_none() || t.class != detections[d].class {
                    return 1e5;
                }
                let iou = b.iou(&detections[d].bbox);
                let sim = if fuse { iou * detections[d].score } else { iou };
                1.0 - sim
            }
            (false, false) => 0.0,
            _ => half,
        });
        let pairs = self.assigner.hungarian(&self.cost, f64::INFINITY);
        for &(r, c) in pairs {
            if r >= n || c >= m || self.cost.get(r, c) > limit {
                continue;
            }
            let (i, d) = (self.rows[r], self.cols[c]);
            let Some(z) = self.measured[d] else { continue };
            let t = &mut self.tracks[i];
            t.kf.update(z, &noise(&self.kalman, t.kf.position()[3]));
            t.state = State::Tracked;
            t.activated = true;
            t.end_frame = frame;
            self.det_free[d] = false;
            self.matched[i] = true;
        }
    }
}

impl FrameTracker for ByteTracker {
    fn update(&mut self, frame: u32, detections: &[Detection]) -> &[Track] {
        self.frame_id = self.frame_id.saturating_add(1);
        self.out.clear();
        self.measured.clear();
        self.measured.extend(detections.iter().map(|d| to_xyah(&d.bbox)));
        self.det_free.clear();
        self.det_free.extend(self.measured.iter().map(Option::is_some));
        // predict the confirmed tracks, tracked and lost (`multi_predict(strack_pool)`; a lost
        // track's height velocity is zeroed first)
        let k = self.kalman;
        for t in self.tracks.iter_mut().filter(|t| t.activated) {
            if t.state != State::Tracked {
                t.kf.stop(3);
            }
            t.kf.predict(&noise(&k, t.kf.position()[3]));
        }
        self.matched.clear();
        self.matched.resize(self.tracks.len(), false);

        // 1. confirmed tracks (tracked and lost) against the high detections
        self.rows.clear();
        self.rows.extend((0..self.tracks.len()).filter(|&i| self.tracks[i].activated));
        self.associate(frame, detections, Band::High, true, self.config.match_thresh);
        // 2. BYTE: the tracked ones left against the low detections
        self.rows.clear();
        self.rows.extend(
            (0..self.tracks.len())
                .filter(|&i| self.tracks[i].activated && !self.matched[i] && self.tracks[i].state == State::Tracked),
        );
        self.associate(frame, detections, Band::Low, false, 0.5);
        for (t, &m) in self.tracks.iter_mut().zip(&self.matched) {
            if t.activated && !m && t.state == State::Tracked {
                t.state = State::Lost;
            }
        }
        // 3. the unconfirmed tracks against the high detections left
        self.rows.clear();
        self.rows.extend((0..self.tracks.len()).filter(|&i| !self.tracks[i].activated));
        self.associate(frame, detections, Band::High, true, 0.7);
        for (t, &m) in self.tracks.iter_mut().zip(&self.matched) {
            if !t.activated && !m {
                t.removed = true;
            }
        }
        // 4. new tracks from the high detections left
        let det_thresh = self.config.track_thresh + 0.1;
        for (d, det) in detections.iter().enumerate() {
            let Some(z) = self.measured[d] else { continue };
            if !self.det_free[d] || det.score < det_thresh {
                continue;
            }
            self.tracks.push(ByteTrack {
                id: self.next_id,
                class: det.class,
                kf: ConstantVelocity::new(z, initial_variance(&self.kalman, &z)),
                state: State::Tracked,
                activated: self.frame_id == 1,
                end_frame: frame,
                removed: false,
            });
            self.next_id = self.next_id.wrapping_add(1).max(1);
        }
        // 5. lost tracks past the buffer
        let max_lost = self.config.max_time_lost();
        for t in &mut self.tracks {
            if t.state == State::Lost && frame.saturating_sub(t.end_frame) > max_lost {
                t.removed = true;
            }
        }
        self.tracks.retain(|t| !t.removed);
        let c = self.config;
        for t in &self.tracks {
            if t.activated && t.state == State::Tracked && t.end_frame == frame {
                if let Some(bbox) = from_xyah(t.kf.position()) {
                    if bbox.w / bbox.h <= c.aspect_ratio_thresh && bbox.w * bbox.h > c.min_box_area {
                        self.out.push(Track::in_image(t.id, frame, t.class, bbox));
                    }
                }
            }
        }
        self.out.sort_unstable_by_key(|t| t.id);
        &self.out
    }

    fn idle(&self) -> bool {
        self.tracks.is_empty() && self.frame_id > 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vibe_shared::BBox;

    fn det(frame: u32, x: f64, score: f64) -> Detection {
        Detection { frame, bbox: BBox::new(x, 10.0, 20.0, 40.0), score, class: None, ground: None }
    }

    #[test]
    fn a_low_score_detection_continues_a_track_but_never_starts_one() {
        let mut t = ByteTracker::new(ByteTrackConfig::default());
        for f in 1..=5 {
            assert_eq!(t.update(f, &[det(f, 2.0 * f as f64, 0.9)]).len(), 1, "frame {f}");
        }
        // the score drops below track_thresh: BYTE's second association keeps the id
        for f in 6..=8 {
            let out = t.update(f, &[det(f, 2.0 * f as f64, 0.3)]);
            assert_eq!(out.iter().map(|r| r.id).collect::<Vec<_>>(), [1], "frame {f}");
        }
        // a low detection elsewhere starts nothing
        let mut fresh = ByteTracker::new(ByteTrackConfig::default());
        for f in 1..=5 {
            assert!(fresh.update(f, &[det(f, 500.0, 0.5)]).is_empty());
        }
        assert!(fresh.tracks.is_empty());
    }

    #[test]
    fn new_tracks_wait_a_frame_and_lost_tracks_come_back_within_the_buffer() {
        let mut t = ByteTracker::new(ByteTrackConfig { frame_rate: 10.0, ..ByteTrackConfig::default() });
        assert_eq!(t.config().max_time_lost(), 10);
        t.update(1, &[]);
        // born in frame 2 (unconfirmed), confirmed by its match in frame 3
        assert!(t.update(2, &[det(2, 0.0, 0.9)]).is_empty());
        assert_eq!(t.update(3, &[det(3, 0.0, 0.9)]).len(), 1);
        let id = t.update(4, &[det(4, 0.0, 0.9)])[0].id;
        // missed 5 frames, back where it was: re-activated with its id
        for f in 5..=9 {
            assert!(t.update(f, &[]).is_empty());
        }
        assert_eq!(t.update(10, &[det(10, 0.0, 0.9)])[0].id, id);
        // missed more than max_time_lost frames: removed
        for f in 11..=21 {
            t.update(f, &[]);
        }
        assert!(t.tracks.is_empty());
    }

    #[test]
    fn classes_are_never_mixed_and_odd_boxes_are_ignored() {
        let mut t = ByteTracker::new(ByteTrackConfig::default());
        let car = |f| Detection { class: Some(RoadUserClass::Car), ..det(f, 0.0, 0.9) };
        let ped = |f| Detection { class: Some(RoadUserClass::Pedestrian), ..det(f, 0.0, 0.9) };
        let car_id = (1..=3).map(|f| t.update(f, &[car(f)])[0].id).last().unwrap();
        // a pedestrian where the car was: a new (unconfirmed) track, not the car's
        assert!(t.update(4, &[ped(4)]).is_empty());
        let out = t.update(5, &[ped(5)]);
        assert_eq!(out.len(), 1);
        assert_ne!(out[0].id, car_id);
        assert_eq!(out[0].class, Some(RoadUserClass::Pedestrian));
        let bad = Detection { bbox: BBox::new(f64::NAN, 0.0, -1.0, 0.0), ..det(6, 0.0, 0.9) };
        let n = t.tracks.len();
        t.update(6, &[bad]);
        assert!(t.tracks.len() <= n, "an odd box starts no track");
    }
}
