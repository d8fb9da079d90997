//! Camera-motion compensation: how the image moved between two frames, as a 2-D affine map of
//! the earlier frame's pixels into the later one's (BoT-SORT's global motion compensation). A
//! tracker in image space moves its predictions by it before associating, so a panning, swaying
//! or zooming camera does not carry every track away from its object.

use vibe_shared::BBox;

/// `p ↦ a·p + t`: the previous frame's pixel `p` where the current frame sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageMotion {
    /// The linear part (row-major 2×2).
    pub a: [[f64; 2]; 2],
    /// The translation, pixels.
    pub t: [f64; 2],
}

impl ImageMotion {
    /// No motion.
    pub const IDENTITY: ImageMotion = ImageMotion { a: [[1.0, 0.0], [0.0, 1.0]], t: [0.0, 0.0] };

    /// A point moved.
    pub fn apply(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        let a = &self.a;
        [a[0][0] * x + a[0][1] * y + self.t[0], a[1][0] * x + a[1][1] * y + self.t[1]]
    }

    /// A vector (a velocity) moved: the linear part only.
    pub fn apply_vector(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        let a = &self.a;
        [a[0][0] * x + a[0][1] * y, a[1][0] * x + a[1][1] * y]
    }

    /// The map's scale: √|det a| (1 for a pure shift or rotation).
    pub fn scale(&self) -> f64 {
        let a = &self.a;
        (a[0][0] * a[1][1] - a[0][1] * a[1][0]).abs().sqrt()
    }

    /// Whether every number is finite and the scale is within a factor of 2 of 1 (anything
    /// else is a failed estimate, not a camera's motion between two frames).
    pub fn is_plausible(&self) -> bool {
        let finite = self.a.iter().flatten().chain(&self.t).all(|v| v.is_finite());
        finite && (0.5..=2.0).contains(&self.scale())
    }

    /// A box moved: its centre by the map, its size by the scale.
    pub fn apply_box(&self, b: &BBox) -> BBox {
        let [cx, cy] = self.apply([b.x + 0.5 * b.w, b.y + 0.5 * b.h]);
        let s = self.scale();
        let (w, h) = (s * b.w, s * b.h);
        BBox::new(cx - 0.5 * w, cy - 0.5 * h, w, h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_similarity_moves_points_vectors_and_boxes() {
        let m = ImageMotion { a: [[2.0, 0.0], [0.0, 2.0]], t: [10.0, -5.0] };
        assert_eq!(m.apply([1.0, 1.0]), [12.0, -3.0]);
        assert_eq!(m.apply_vector([1.0, 1.0]), [2.0, 2.0]);
        assert_eq!(m.scale(), 2.0);
        assert_eq!(m.apply_box(&BBox::new(0.0, 0.0, 2.0, 4.0)), BBox::new(10.0, -5.0, 4.0, 8.0));
        assert_eq!(ImageMotion::IDENTITY.apply_box(&BBox::new(1.0, 2.0, 3.0, 4.0)), BBox::new(1.0, 2.0, 3.0, 4.0));
        assert!(m.is_plausible());
        assert!(!ImageMotion { a: [[3.0, 0.0], [0.0, 3.0]], t: [0.0; 2] }.is_plausible());
        assert!(!ImageMotion { t: [f64::NAN, 0.0], ..ImageMotion::IDENTITY }.is_plausible());
    }
}
