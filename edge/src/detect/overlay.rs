//! Drawing detections onto a frame for a person to look at (`vibe-edge detect --overlay`).

use opencv::core::{Mat, Point, Rect, Scalar};
use opencv::imgproc;

use vibe_shared::RoadUserClass;

use super::Candidate;

/// BGR colour of a class's boxes.
pub fn class_colour(class: RoadUserClass) -> Scalar {
    match class {
        RoadUserClass::Car => Scalar::new(0.0, 200.0, 0.0, 0.0),
        RoadUserClass::Bus => Scalar::new(255.0, 128.0, 0.0, 0.0),
        RoadUserClass::Truck => Scalar::new(0.0, 128.0, 255.0, 0.0),
        RoadUserClass::Pedestrian => Scalar::new(0.0, 0.0, 255.0, 0.0),
        RoadUserClass::Bicycle => Scalar::new(255.0, 0.0, 255.0, 0.0),
    }
}

/// Draws each box with its class name and score above it.
pub fn draw(frame: &mut Mat, boxes: &[Candidate]) -> opencv::Result<()> {
    for b in boxes {
        let colour = class_colour(b.class);
        let r = Rect::new(b.bbox.x as i32, b.bbox.y as i32, b.bbox.w.max(1.0) as i32, b.bbox.h.max(1.0) as i32);
        imgproc::rectangle(frame, r, colour, 2, imgproc::LINE_8, 0)?;
        let label = format!("{} {:.2}", b.class.name(), b.score);
        let at = Point::new(r.x, (r.y - 4).max(12));
        imgproc::put_text(frame, &label, at, imgproc::FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, imgproc::LINE_AA, false)?;
    }
    Ok(())
}
