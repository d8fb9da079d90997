//! Box conversions the trackers share (SORT's `convert_bbox_to_z` / `convert_x_to_bbox`) and the
//! IOU cost.

use vibe_shared::BBox;

/// A box as SORT's measurement: centre u, centre v, area s, aspect ratio r = w / h.
pub fn to_centre_area_aspect(b: &BBox) -> [f64; 4] {
    let c = b.centre();
    [c.u, c.v, b.w * b.h, b.w / b.h]
}

/// The box of a SORT state (u, v, s, r); `None` when the area or the aspect is not positive
/// and finite (the state has drifted into no box at all).
pub fn from_centre_area_aspect([u, v, s, r]: [f64; 4]) -> Option<BBox> {
    let w = (s * r).sqrt();
    let h = s / w;
    (w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0).then(|| BBox::new(u - 0.5 * w, v - 0.5 * h, w, h))
}

/// The box of the same size as `b`, moved so that its centre is at `(u, v)`.
pub fn centred_at(b: &BBox, u: f64, v: f64) -> BBox {
    BBox::new(u - 0.5 * b.w, v - 0.5 * b.h, b.w, b.h)
}

/// The IOU cost of pairing two boxes: 1 − IoU, in [0, 1].
pub fn iou_cost(a: &BBox, b: &BBox) -> f64 {
    1.0 - a.iou(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let b = BBox::new(10.0, 20.0, 30.0, 60.0);
        let z = to_centre_area_aspect(&b);
        assert_eq!(z, [25.0, 50.0, 1800.0, 0.5]);
        let back = from_centre_area_aspect(z).unwrap();
        for (x, y) in [(back.x, b.x), (back.y, b.y), (back.w, b.w), (back.h, b.h)] {
            assert!((x - y).abs() < 1e-9);
        }
        assert_eq!(from_centre_area_aspect([0.0, 0.0, -1.0, 0.5]), None);
        assert_eq!(from_centre_area_aspect([0.0, 0.0, 0.0, 0.5]), None);
        assert_eq!(from_centre_area_aspect([0.0, 0.0, f64::NAN, 0.5]), None);
        assert_eq!(centred_at(&b, 0.0, 0.0), BBox::new(-15.0, -30.0, 30.0, 60.0));
        assert_eq!(iou_cost(&b, &b), 0.0);
    }
}
