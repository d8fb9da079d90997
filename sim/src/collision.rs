//! Oriented boxes on the ground and their overlap test (separating axes), for collision checks
//! between agents.

use vibe_shared::{GroundPoint, TrajectoryPoint};

/// A rectangle on the ground: centre, heading of its length axis, length and width (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientedBox {
    /// Centre.
    pub centre: GroundPoint,
    /// Heading of the length axis, radians from +x.
    pub heading: f64,
    /// Extent along the heading, metres.
    pub length: f64,
    /// Extent across the heading, metres.
    pub width: f64,
}

impl OrientedBox {
    /// The footprint of a trajectory point.
    pub fn of(p: &TrajectoryPoint) -> Self {
        Self { centre: GroundPoint::new(p.x, p.y), heading: p.psi_rad, length: p.length, width: p.width }
    }

    /// The four corners, counter-clockwise.
    pub fn corners(&self) -> [GroundPoint; 4] {
        let (s, c) = self.heading.sin_cos();
        let (hl, hw) = (0.5 * self.length, 0.5 * self.width);
        let at = |l: f64, w: f64| GroundPoint::new(self.centre.x + l * c - w * s, self.centre.y + l * s + w * c);
        [at(hl, -hw), at(hl, hw), at(-hl, hw), at(-hl, -hw)]
    }

    /// Radius of the circle around the centre that holds the box.
    pub fn radius(&self) -> f64 {
        0.5 * self.length.hypot(self.width)
    }

    /// Whether the two boxes overlap (touching counts as overlapping when `margin` ≥ 0; a
    /// positive `margin` grows both boxes by that much on every side).
    pub fn overlaps(&self, other: &OrientedBox, margin: f64) -> bool {
        let reach = self.radius() + other.radius() + 2.0 * margin.max(0.0);
        let (dx, dy) = (self.centre.x - other.centre.x, self.centre.y - other.centre.y);
        if dx * dx + dy * dy > reach * reach {
            return false;
        }
        let (a, b) = (self.corners(), other.corners());
        for h in [self.heading, other.heading] {
            for axis in [(h.cos(), h.sin()), (-h.sin(), h.cos())] {
                let proj = |cs: &[GroundPoint; 4]| {
                    cs.iter()
                        .map(|p| p.x * axis.0 + p.y * axis.1)
                        .fold((f64::INFINITY, f64::NEG_INFINITY), |m, v| (m.0.min(v), m.1.max(v)))
                };
                let (pa, pb) = (proj(&a), proj(&b));
                if pa.1 + margin < pb.0 - margin || pb.1 + margin < pa.0 - margin {
                    return false;
                }
            }
        }
        true
    }
}

/// Every pair of vehicles whose boxes overlap in the same frame: (frame, track id, track id),
/// sorted. Pedestrians and two-wheelers are left out (`vehicles_only`) or kept.
pub fn overlapping_pairs(points: &[TrajectoryPoint], vehicles_only: bool) -> Vec<(u32, u32, u32)> {
    let mut by_frame: Vec<&TrajectoryPoint> =
        points.iter().filter(|p| !vehicles_only || p.agent_type.is_vehicle()).collect();
    by_frame.sort_by_key(|p| (p.frame_id, p.track_id));
    let mut out = Vec::new();
    for frame in by_frame.chunk_by(|a, b| a.frame_id == b.frame_id) {
        for (i, a) in frame.iter().enumerate() {
            let ba = OrientedBox::of(a);
            for b in &frame[i + 1..] {
                if ba.overlaps(&OrientedBox::of(b), 0.0) {
                    out.push((a.frame_id, a.track_id, b.track_id));
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bx(x: f64, y: f64, h: f64) -> OrientedBox {
        OrientedBox { centre: GroundPoint::new(x, y), heading: h, length: 4.0, width: 2.0 }
    }

    #[test]
    fn overlap_is_symmetric_and_right() {
        let cases = [
            (bx(0.0, 0.0, 0.0), bx(3.9, 0.0, 0.0), true),
            (bx(0.0, 0.0, 0.0), bx(4.1, 0.0, 0.0), false),
            (bx(0.0, 0.0, 0.0), bx(0.0, 2.1, 0.0), false),
            (bx(0.0, 0.0, 0.0), bx(0.0, 2.1, std::f64::consts::FRAC_PI_2), true),
            // diagonal boxes whose bounding circles overlap but whose sides do not
            (bx(0.0, 0.0, 0.785), bx(2.6, -2.6, 0.785), false),
        ];
        for (a, b, want) in cases {
            assert_eq!(a.overlaps(&b, 0.0), want, "{a:?} {b:?}");
            assert_eq!(b.overlaps(&a, 0.0), want, "symmetric");
        }
        assert!(bx(0.0, 0.0, 0.0).overlaps(&bx(4.1, 0.0, 0.0), 0.1));
    }
}
