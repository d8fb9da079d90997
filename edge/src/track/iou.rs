//! Baseline: the IOU tracker of Bochinski, Eiselein and Sikora (AVSS 2017). No motion model and
//! no assignment: each active track greedily takes the detection with the highest IoU to its
//! last box; a track that finds none ends, and is kept only if it lasted `t_min` frames and its
//! best score reached `sigma_h`.
//!
//! Both conditions only ever become true, so instead of waiting for a track's end this reports a
//! track from the frame it qualifies, with the rows it had until then (exactly the rows of the
//! original's output, frame by frame).

use super::{remember, FrameTracker, History, HISTORY};
use vibe_shared::{BBox, Detection, RoadUserClass, Track};

/// The IOU tracker's parameters; the defaults are those of the authors' repository.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IouConfig {
    /// Detections scoring below this are ignored (default 0).
    pub sigma_l: f64,
    /// A track is kept only if one of its detections scores at least this (default 0.5).
    pub sigma_h: f64,
    /// Minimum IoU to extend a track (default 0.5).
    pub sigma_iou: f64,
    /// Minimum track length in frames (default 2; at most 32 are remembered, so larger values
    /// count as 32).
    pub t_min: u32,
    /// Tracks and detections per frame the buffers are sized for (more grows them once).
    pub capacity: usize,
}

impl Default for IouConfig {
    fn default() -> Self {
        Self { sigma_l: 0.0, sigma_h: 0.5, sigma_iou: 0.5, t_min: 2, capacity: 64 }
    }
}

/// One active track.
#[derive(Debug, Clone)]
struct IouTrack {
    id: u32,
    class: Option<RoadUserClass>,
    last: BBox,
    length: u32,
    max_score: f64,
    reported: bool,
    history: History,
}

/// The IOU tracker.
#[derive(Debug, Clone)]
pub struct IouTracker {
    config: IouConfig,
    active: Vec<IouTrack>,
    taken: Vec<bool>,
    next_id: u32,
    out: Vec<Track>,
}

impl IouTracker {
    /// A tracker with `config`, buffers sized for `config.capacity` objects.
    pub fn new(config: IouConfig) -> Self {
        let n = config.capacity.max(1);
        Self {
            config,
            active: Vec::with_capacity(2 * n),
            taken: Vec::with_capacity(n),
            next_id: 1,
            out: Vec::with_capacity(HISTORY * n),
        }
    }
}

impl FrameTracker for IouTracker {
    fn idle(&self) -> bool {
        self.active.is_empty()
    }

    fn update(&mut self, frame: u32, detections: &[Detection]) -> &[Track] {
        self.out.clear();
        let c = self.config;
        self.taken.clear();
        self.taken.extend(detections.iter().map(|d| d.score < c.sigma_l));
        let t_min = c.t_min.min(HISTORY as u32);
        let (taken, out) = (&mut self.taken, &mut self.out);
        self.active.retain_mut(|t| {
            let best = detections
                .iter()
                .enumerate()
                .filter(|&(i, d)| !taken[i] && d.class == t.class)
                .map(|(i, d)| (i, t.last.iou(&d.bbox)))
                .fold(None, |best: Option<(usize, f64)>, (i, iou)| match best {
                    Some((_, b)) if b >= iou => best,
                    _ => Some((i, iou)),
                });
            match best {
                Some((i, iou)) if iou >= c.sigma_iou => {
                    taken[i] = true;
                    let d = &detections[i];
                    t.last = d.bbox;
                    t.length = t.length.saturating_add(1);
                    t.max_score = t.max_score.max(d.score);
                    report(t, frame, c, t_min, out);
                    true
                }
                _ => false,
            }
        });
        for (i, d) in detections.iter().enumerate() {
            if !self.taken[i] {
                let mut t = IouTrack {
                    id: self.next_id,
                    class: d.class,
                    last: d.bbox,
                    length: 1,
                    max_score: d.score,
                    reported: false,
                    history: History::new(),
                };
                self.next_id = self.next_id.wrapping_add(1).max(1);
                report(&mut t, frame, c, t_min, &mut self.out);
                self.active.push(t);
            }
        }
        &self.out
    }
}

/// Record this frame's row of `t`; once the track qualifies, report it (with what it had).
fn report(t: &mut IouTrack, frame: u32, c: IouConfig, t_min: u32, out: &mut Vec<Track>) {
    let row = Track::in_image(t.id, frame, t.class, t.last);
    if t.reported {
        out.push(row);
        return;
    }
    remember(&mut t.history, row);
    if t.length >= t_min && t.max_score >= c.sigma_h {
        t.reported = true;
        out.extend_from_slice(&t.history);
        t.history.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(frame: u32, x: f64, score: f64) -> Detection {
        Detection { frame, bbox: BBox::new(x, 0.0, 20.0, 40.0), score, class: None, ground: None }
    }

    #[test]
    fn tracks_are_reported_once_they_qualify_with_their_first_rows() {
        let mut t = IouTracker::new(IouConfig { t_min: 3, ..IouConfig::default() });
        assert!(t.update(1, &[det(1, 0.0, 0.9)]).is_empty());
        assert!(t.update(2, &[det(2, 1.0, 0.9)]).is_empty());
        let out = t.update(3, &[det(3, 2.0, 0.9)]).to_vec();
        assert_eq!(out.iter().map(|r| (r.id, r.frame)).collect::<Vec<_>>(), [(1, 1), (1, 2), (1, 3)]);
        assert_eq!(t.update(4, &[det(4, 3.0, 0.9)]).len(), 1);
        // a jump below sigma_iou ends the track; the new one never scores sigma_h
        assert!(t.update(5, &[det(5, 100.0, 0.4)]).is_empty());
        assert!(t.update(6, &[det(6, 100.0, 0.4)]).is_empty());
        assert!(t.update(7, &[det(7, 100.0, 0.4)]).is_empty());
    }

    #[test]
    fn greedy_best_iou() {
        let mut t = IouTracker::new(IouConfig { t_min: 1, ..IouConfig::default() });
        t.update(1, &[det(1, 0.0, 0.9)]);
        let out = t.update(2, &[det(2, 8.0, 0.9), det(2, 2.0, 0.9)]).to_vec();
        let id1 = out.iter().find(|r| r.id == 1).unwrap();
        assert_eq!(id1.bbox.x, 2.0);
        assert_eq!(out.len(), 2);
    }
}
