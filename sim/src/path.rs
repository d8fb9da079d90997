//! Arc-length parameterised polylines: the lane centre lines agents follow.

use vibe_shared::GroundPoint;

/// A polyline with its cumulative arc length, so a position can be looked up by distance.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    points: Vec<GroundPoint>,
    /// `cumulative[i]`: arc length from the first point to `points[i]`.
    cumulative: Vec<f64>,
}

/// A point on a path: where, and which way the path runs there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose2 {
    /// Position, metres.
    pub at: GroundPoint,
    /// Heading, radians from +x towards +y.
    pub heading: f64,
}

impl Path {
    /// A path through `points`; repeated consecutive points are dropped. `None` with fewer
    /// than two distinct points or a non-finite coordinate.
    pub fn new(points: Vec<GroundPoint>) -> Option<Self> {
        let mut kept: Vec<GroundPoint> = Vec::with_capacity(points.len());
        for p in points {
            if !p.x.is_finite() || !p.y.is_finite() {
                return None;
            }
            if kept.last().is_none_or(|q| q.distance(p) > 1e-9) {
                kept.push(p);
            }
        }
        if kept.len() < 2 {
            return None;
        }
        let mut cumulative = Vec::with_capacity(kept.len());
        let mut s = 0.0;
        cumulative.push(0.0);
        for w in kept.windows(2) {
            s += w[0].distance(w[1]);
            cumulative.push(s);
        }
        Some(Self { points: kept, cumulative })
    }

    /// Total arc length, metres.
    pub fn length(&self) -> f64 {
        self.cumulative.last().copied().unwrap_or(0.0)
    }

    /// The polyline's corners.
    pub fn points(&self) -> &[GroundPoint] {
        &self.points
    }

    /// The segment index holding arc length `s` (clamped to the path).
    fn segment(&self, s: f64) -> usize {
        let i = self.cumulative.partition_point(|&c| c <= s);
        i.saturating_sub(1).min(self.points.len() - 2)
    }

    /// Position and heading at arc length `s` (clamped to `[0, length]`).
    pub fn pose(&self, s: f64) -> Pose2 {
        let s = s.clamp(0.0, self.length());
        let i = self.segment(s);
        let (a, b) = (self.points[i], self.points[i + 1]);
        let len = self.cumulative[i + 1] - self.cumulative[i];
        let t = if len > 0.0 { (s - self.cumulative[i]) / len } else { 0.0 };
        Pose2 {
            at: GroundPoint::new(a.x + t * (b.x - a.x), a.y + t * (b.y - a.y)),
            heading: (b.y - a.y).atan2(b.x - a.x),
        }
    }

    /// Curvature (1/m, unsigned) around arc length `s`: the heading change over a window of
    /// `window` metres centred on `s`, divided by the window.
    pub fn curvature(&self, s: f64, window: f64) -> f64 {
        let a = self.pose(s - 0.5 * window).heading;
        let b = self.pose(s + 0.5 * window).heading;
        wrap_angle(b - a).abs() / window.max(1e-6)
    }

    /// Arc length of the point of the path nearest to `p`, and the distance to it.
    pub fn project(&self, p: GroundPoint) -> (f64, f64) {
        let mut best = (0.0, f64::INFINITY);
        for (i, w) in self.points.windows(2).enumerate() {
            let (dx, dy) = (w[1].x - w[0].x, w[1].y - w[0].y);
            let len2 = dx * dx + dy * dy;
            let t = (((p.x - w[0].x) * dx + (p.y - w[0].y) * dy) / len2).clamp(0.0, 1.0);
            let q = GroundPoint::new(w[0].x + t * dx, w[0].y + t * dy);
            let d = q.distance(p);
            if d < best.1 {
                best = (self.cumulative[i] + t * len2.sqrt(), d);
            }
        }
        best
    }
    /// Arc length of the point of the path nearest to `p` among those with arc length in
    /// `[lo, hi]` (clamped to the path).
    pub fn project_within(&self, p: GroundPoint, lo: f64, hi: f64) -> f64 {
        let (lo, hi) = (lo.max(0.0), hi.min(self.length()));
        if hi <= lo {
            return lo.min(self.length());
        }
        let mut best = (lo, f64::INFINITY);
        for (i, w) in self.points.windows(2).enumerate() {
            let (a, b) = (self.cumulative[i], self.cumulative[i + 1]);
            if b < lo || a > hi {
                continue;
            }
            let (dx, dy) = (w[1].x - w[0].x, w[1].y - w[0].y);
            let len = b - a;
            let t = ((p.x - w[0].x) * dx + (p.y - w[0].y) * dy) / (len * len);
            let s = (a + t * len).clamp(lo.max(a), hi.min(b));
            let q = self.pose(s).at;
            let d = q.distance(p);
            if d < best.1 {
                best = (s, d);
            }
        }
        best.0
    }
}

/// An angle wrapped into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let mut r = a.rem_euclid(t);
    if r > std::f64::consts::PI {
        r -= t;
    }
    r
}

/// Samples of a cubic Bézier curve from `p0` to `p3` with control points `p1`, `p2`
/// (`n + 1` points, both ends included).
pub fn bezier(p0: GroundPoint, p1: GroundPoint, p2: GroundPoint, p3: GroundPoint, n: usize) -> Vec<GroundPoint> {
    (0..=n)
        .map(|k| {
            let t = k as f64 / n.max(1) as f64;
            let u = 1.0 - t;
            let (a, b, c, d) = (u * u * u, 3.0 * u * u * t, 3.0 * u * t * t, t * t * t);
            GroundPoint::new(a * p0.x + b * p1.x + c * p2.x + d * p3.x, a * p0.y + b * p1.y + c * p2.y + d * p3.y)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arc_length_and_pose() {
        let p = Path::new(vec![
            GroundPoint::new(0.0, 0.0),
            GroundPoint::new(3.0, 0.0),
            GroundPoint::new(3.0, 0.0),
            GroundPoint::new(3.0, 4.0),
        ])
        .unwrap();
        assert_eq!(p.length(), 7.0);
        assert_eq!(p.points().len(), 3, "the repeated point is dropped");
        let q = p.pose(1.5);
        assert_eq!((q.at.x, q.at.y, q.heading), (1.5, 0.0, 0.0));
        let q = p.pose(5.0);
        assert_eq!((q.at.x, q.at.y), (3.0, 2.0));
        assert!((q.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(p.pose(-1.0).at, GroundPoint::new(0.0, 0.0));
        assert_eq!(p.pose(99.0).at, GroundPoint::new(3.0, 4.0));
        let (s, d) = p.project(GroundPoint::new(4.0, 1.0));
        assert!((s - 4.0).abs() < 1e-12 && (d - 1.0).abs() < 1e-12);
        assert!((p.curvature(3.0, 2.0) - std::f64::consts::FRAC_PI_2 / 2.0).abs() < 1e-12);
        assert!(Path::new(vec![GroundPoint::new(1.0, 1.0); 4]).is_none());
        assert!(Path::new(vec![GroundPoint::new(f64::NAN, 1.0), GroundPoint::new(0.0, 0.0)]).is_none());
    }

    #[test]
    fn angles_wrap() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
        let b = bezier(
            GroundPoint::new(0.0, 0.0),
            GroundPoint::new(1.0, 0.0),
            GroundPoint::new(2.0, 0.0),
            GroundPoint::new(3.0, 0.0),
            3,
        );
        assert_eq!(b[1], GroundPoint::new(1.0, 0.0));
    }
}
