//! Harder variants of a MOTChallenge sequence, for a development protocol that does not only
//! reward static cameras at one frame rate: the same seeded camera motion applied to detections
//! and ground truth alike (a panning, swaying, zooming camera), and lower frame rates (every
//! `k`-th frame kept, renumbered).
//!
//! Both transform whole files of [`MotRow`]s, so the same tracker and scorer run on a variant as on
//! the original. A perfect tracker scores the same on a variant as on the original (ground truth
//! and detections move together); a tracker whose predictions assume a still camera, or whose
//! lifetimes are frame counts, does not.

use super::cmc::ImageMotion;
use vibe_shared::formats::mot::MotRow;
use vibe_shared::rng::SplitMix64;
use vibe_shared::BBox;

/// A camera's motion as a seeded random process, in units per second so that the same motion is
/// drawn at any frame rate: the pan velocity (pixels per second, both axes) and the zoom rate
/// (log scale per second) are Ornstein–Uhlenbeck processes (stationary standard deviation,
/// correlation time), integrated into a shift and a scale about a centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMotion {
    /// Stationary standard deviation of the pan velocity, pixels per second (default 80: a
    /// handheld or vehicle camera sweeping a 640-pixel-wide view in about 8 s).
    pub pan_px_s: f64,
    /// Correlation time of the pan velocity, seconds (default 1).
    pub pan_tau_s: f64,
    /// Stationary standard deviation of the zoom rate, log scale per second (default 0.05: 5 %
    /// a second, a camera walking towards or away from the scene).
    pub zoom_per_s: f64,
    /// Correlation time of the zoom rate, seconds (default 2).
    pub zoom_tau_s: f64,
    /// Seed of the process.
    pub seed: u64,
}

impl Default for CameraMotion {
    fn default() -> Self {
        Self { pan_px_s: 80.0, pan_tau_s: 1.0, zoom_per_s: 0.05, zoom_tau_s: 2.0, seed: 1 }
    }
}

/// A camera path: per frame (1-based index `f − 1`), the shift `(tx, ty)` in pixels and the scale
/// about `centre` by which a still camera's image maps into the moving camera's.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraPath {
    centre: [f64; 2],
    frames: Vec<(f64, f64, f64)>,
}

impl CameraPath {
    /// The path of `motion` over frames `1..=frames` at `fps`, scaling about `centre` (pixels).
    pub fn new(motion: &CameraMotion, fps: f64, frames: u32, centre: [f64; 2]) -> Self {
        let dt = 1.0 / if fps.is_finite() && fps > 0.0 { fps } else { 15.0 };
        let mut rng = SplitMix64::new(motion.seed);
        // exact discretisation of an OU process: decay a, innovation of the stationary std
        let ou = |tau: f64| {
            let a = (-dt / tau.max(1e-9)).exp();
            (a, (1.0 - a * a).sqrt())
        };
        let ((pa, pb), (za, zb)) = (ou(motion.pan_tau_s), ou(motion.zoom_tau_s));
        let (mut vx, mut vy, mut w) = (0.0f64, 0.0f64, 0.0f64);
        let (mut tx, mut ty, mut log_s) = (0.0f64, 0.0f64, 0.0f64);
        let mut out = Vec::with_capacity(frames as usize);
        for _ in 0..frames {
            out.push((tx, ty, log_s.exp()));
            vx = pa * vx + pb * motion.pan_px_s * rng.normal();
            vy = pa * vy + pb * motion.pan_px_s * rng.normal();
            w = za * w + zb * motion.zoom_per_s * rng.normal();
            tx += vx * dt;
            ty += vy * dt;
            log_s += w * dt;
        }
        Self { centre, frames: out }
    }

    /// The box `b` of frame `frame` as the moving camera sees it (`b` unchanged past the path).
    pub fn apply(&self, frame: u32, b: &BBox) -> BBox {
        let Some(&(tx, ty, s)) = (frame as usize).checked_sub(1).and_then(|i| self.frames.get(i)) else {
            return *b;
        };
        let [cx, cy] = self.centre;
        BBox::new(cx + s * (b.x - cx) + tx, cy + s * (b.y - cy) + ty, s * b.w, s * b.h)
    }

    /// How the image moves from frame `frame − 1` to `frame` along the path (the motion a
    /// perfect camera-motion estimate would give the tracker); `None` for frame 1 and past the
    /// path.
    pub fn motion(&self, frame: u32) -> Option<ImageMotion> {
        let i = (frame as usize).checked_sub(1)?;
        let (&(tx0, ty0, s0), &(tx1, ty1, s1)) = (self.frames.get(i.checked_sub(1)?)?, self.frames.get(i)?);
        // p1 = c + s1 (p0' − c) + t1 with p0' = c + (p0 − c − t0) / s0: a scale r = s1 / s0
        let r = s1 / s0;
        let [cx, cy] = self.centre;
        Some(ImageMotion { a: [[r, 0.0], [0.0, r]], t: [cx + tx1 - r * (cx + tx0), cy + ty1 - r * (cy + ty0)] })
    }

    /// [`motion`](Self::motion) for every frame, indexed by frame (0 and 1: none).
    pub fn motions(&self) -> Vec<Option<ImageMotion>> {
        (0..=self.frames.len() as u32).map(|f| self.motion(f)).collect()
    }

    /// Every row moved by the path (frames, ids, scores and other columns kept).
    pub fn apply_rows(&self, rows: &[MotRow]) -> Vec<MotRow> {
        rows.iter().map(|r| MotRow { bbox: self.apply(r.frame, &r.bbox), ..*r }).collect()
    }
}

/// The centre of the boxes' extent (the middle of the smallest rectangle holding every box):
/// where a camera path of a sequence scales about. `[0, 0]` for no rows.
pub fn extent_centre(rows: &[MotRow]) -> [f64; 2] {
    let finite = rows.iter().map(|r| r.bbox).filter(|b| [b.x, b.y, b.w, b.h].iter().all(|v| v.is_finite()));
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for b in finite {
        lo = [lo[0].min(b.x), lo[1].min(b.y)];
        hi = [hi[0].max(b.x + b.w), hi[1].max(b.y + b.h)];
    }
    if lo[0].is_finite() {
        [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])]
    } else {
        [0.0, 0.0]
    }
}

/// Every `k`-th frame kept (frames 1, 1 + k, 1 + 2k, …), renumbered 1, 2, 3, …: the sequence at
/// `1 / k` of its frame rate. `k` 0 or 1 keeps every row.
pub fn every_kth_frame(rows: &[MotRow], k: u32) -> Vec<MotRow> {
    if k <= 1 {
        return rows.to_vec();
    }
    rows.iter()
        .filter(|r| r.frame >= 1 && (r.frame - 1) % k == 0)
        .map(|r| MotRow { frame: (r.frame - 1) / k + 1, ..*r })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use vibe_shared::formats::mot::NONE;

    fn row(frame: u32, x: f64) -> MotRow {
        MotRow { frame, id: 1, bbox: BBox::new(x, 10.0, 20.0, 40.0), score: 1.0, extra: [NONE; 3] }
    }

    #[test]
    fn the_path_is_seeded_starts_still_and_moves_at_the_same_speed_at_any_rate() {
        let m = CameraMotion::default();
        let a = CameraPath::new(&m, 25.0, 500, [320.0, 240.0]);
        assert_eq!(a, CameraPath::new(&m, 25.0, 500, [320.0, 240.0]));
        assert_ne!(a, CameraPath::new(&CameraMotion { seed: 2, ..m }, 25.0, 500, [320.0, 240.0]));
        assert_eq!(a.apply(1, &BBox::new(1.0, 2.0, 3.0, 4.0)), BBox::new(1.0, 2.0, 3.0, 4.0));
        // mean absolute pan speed in pixels per second, at 25 and at 7 fps: the same process
        let speed = |fps: f64| {
            let p = CameraPath::new(&CameraMotion { zoom_per_s: 0.0, ..m }, fps, (2000.0 * fps) as u32, [0.0; 2]);
            let n = p.frames.len();
            p.frames.windows(2).map(|w| (w[1].0 - w[0].0).abs() * fps).sum::<f64>() / (n - 1) as f64
        };
        let (fast, slow) = (speed(25.0), speed(7.0));
        // E|v| of a normal with std 80: 80·√(2/π) ≈ 63.8
        assert!((fast - 63.8).abs() < 6.0 && (slow - 63.8).abs() < 6.0, "{fast} {slow}");
    }

    #[test]
    fn the_motion_between_frames_maps_one_frame_to_the_next() {
        let p = CameraPath::new(&CameraMotion::default(), 10.0, 50, [320.0, 240.0]);
        let b = BBox::new(100.0, 80.0, 30.0, 60.0);
        for f in 2..=50 {
            let m = p.motion(f).unwrap();
            let (prev, next) = (p.apply(f - 1, &b), p.apply(f, &b));
            let moved = m.apply_box(&prev);
            for (x, y) in [(moved.x, next.x), (moved.y, next.y), (moved.w, next.w), (moved.h, next.h)] {
                assert!((x - y).abs() < 1e-9, "frame {f}: {moved:?} vs {next:?}");
            }
        }
        assert_eq!(p.motion(1), None);
        assert_eq!(p.motion(51), None);
        assert_eq!(p.motions().len(), 51);
    }

    #[test]
    fn every_kth_frame_renumbers() {
        let rows: Vec<MotRow> = (1..=7).map(|f| row(f, f64::from(f))).collect();
        let kept = every_kth_frame(&rows, 3);
        assert_eq!(kept.iter().map(|r| (r.frame, r.bbox.x)).collect::<Vec<_>>(), [(1, 1.0), (2, 4.0), (3, 7.0)]);
        assert_eq!(every_kth_frame(&rows, 1), rows);
        assert_eq!(extent_centre(&rows), [(1.0 + 27.0) / 2.0, 30.0]);
        assert_eq!(extent_centre(&[]), [0.0, 0.0]);
    }
}
