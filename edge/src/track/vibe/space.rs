//! The tracking spaces: where a detection is, in pixels or on the ground plane.

use crate::track::boxes::centred_at;
use vibe_shared::{BBox, Detection, GroundPoint, ImagePoint, RoadUserClass};

/// Where a detection is in the tracking space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Located {
    /// The position the Kalman filter measures (pixels or metres).
    pub position: [f64; 2],
    /// The object's height in the same units: the scale of every gate and noise.
    pub unit: f64,
    /// The box touches the image border, so part of the object is outside the frame and the
    /// position (taken from the visible part) is biased towards the inside of the image.
    pub clipped: bool,
}

/// The tracking space: where a detection is, in the units the tracker works in.
pub trait Projector {
    /// The detection's position and scale, or `None` when it has none in this space (a box
    /// that maps nowhere on the ground); such detections are ignored.
    fn locate(&self, detection: &Detection) -> Option<Located>;
    /// A box of `last`'s size placed where `position` (tracking units) is seen in the image:
    /// where stage 2 expects the object of a track predicted at `position`.
    fn place(&self, last: &BBox, position: [f64; 2], class: Option<RoadUserClass>) -> BBox;
    /// Whether positions are ground-plane metres (then reported in [`crate::track::Track::ground`]).
    fn on_ground(&self) -> bool;
}

/// Image space: the box centre in pixels, scaled by the box height.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ImageSpace;

impl Projector for ImageSpace {
    fn locate(&self, d: &Detection) -> Option<Located> {
        let c = d.bbox.centre();
        (d.bbox.h > 0.0 && c.u.is_finite() && c.v.is_finite()).then_some(Located {
            position: [c.u, c.v],
            unit: d.bbox.h,
            clipped: false,
        })
    }

    fn place(&self, last: &BBox, [u, v]: [f64; 2], _: Option<RoadUserClass>) -> BBox {
        centred_at(last, u, v)
    }

    fn on_ground(&self) -> bool {
        false
    }
}

/// The ground plane through a camera model: boxes mapped to metres, scaled by the class's
/// height (a pedestrian's when the class is unknown).
#[derive(Debug, Clone, Copy)]
pub struct GroundPlane<F, G> {
    /// A box's ground point (its foot point: the middle of the bottom edge on the ground).
    pub to_ground: F,
    /// The pixel where a ground point is seen (the inverse of `to_ground` for the foot point).
    pub to_image: G,
}

impl<F, G> Projector for GroundPlane<F, G>
where
    F: Fn(&BBox, Option<RoadUserClass>) -> Option<GroundPoint>,
    G: Fn(GroundPoint) -> Option<ImagePoint>,
{
    fn locate(&self, d: &Detection) -> Option<Located> {
        let g = (self.to_ground)(&d.bbox, d.class)?;
        let unit = d.class.unwrap_or(RoadUserClass::Pedestrian).height_m();
        (g.x.is_finite() && g.y.is_finite()).then_some(Located { position: [g.x, g.y], unit, clipped: false })
    }

    fn place(&self, last: &BBox, [x, y]: [f64; 2], _: Option<RoadUserClass>) -> BBox {
        match (self.to_image)(GroundPoint::new(x, y)) {
            Some(p) if p.u.is_finite() && p.v.is_finite() => {
                BBox::new(p.u - 0.5 * last.w, p.v - last.h, last.w, last.h)
            }
            _ => *last,
        }
    }

    fn on_ground(&self) -> bool {
        true
    }
}
