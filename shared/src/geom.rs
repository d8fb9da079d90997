//! Points in different frames are different types, so a pixel cannot be passed where a ground
//! point in metres is meant.

use serde::{Deserialize, Serialize};

/// A pixel position in the (distorted, as recorded) image: `u` to the right, `v` down.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ImagePoint {
    pub u: f64,
    pub v: f64,
}

impl ImagePoint {
    pub const fn new(u: f64, v: f64) -> Self {
        Self { u, v }
    }
}

/// A position on the ground plane in metres (local map frame, z up).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GroundPoint {
    pub x: f64,
    pub y: f64,
}

impl GroundPoint {
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }

    /// Euclidean distance in metres.
    pub fn distance(self, other: GroundPoint) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }
}

/// An axis-aligned box in pixels, MOTChallenge convention: top-left corner and size.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BBox {
    pub x: f64,
    pub y: f64,
    pub w: f64,
    pub h: f64,
}

impl BBox {
    pub const fn new(x: f64, y: f64, w: f64, h: f64) -> Self {
        Self { x, y, w, h }
    }

    /// From corner coordinates (x1, y1, x2, y2).
    pub fn from_corners(x1: f64, y1: f64, x2: f64, y2: f64) -> Self {
        Self { x: x1, y: y1, w: x2 - x1, h: y2 - y1 }
    }

    pub fn area(&self) -> f64 {
        self.w.max(0.0) * self.h.max(0.0)
    }

    pub fn centre(&self) -> ImagePoint {
        ImagePoint::new(self.x + 0.5 * self.w, self.y + 0.5 * self.h)
    }

    /// Middle of the bottom edge: where an upright object touches the ground.
    pub fn bottom_centre(&self) -> ImagePoint {
        ImagePoint::new(self.x + 0.5 * self.w, self.y + self.h)
    }

    /// Intersection over union; 0 for disjoint or degenerate boxes.
    pub fn iou(&self, other: &BBox) -> f64 {
        let ix = ((self.x + self.w).min(other.x + other.w) - self.x.max(other.x)).max(0.0);
        let iy = ((self.y + self.h).min(other.y + other.h) - self.y.max(other.y)).max(0.0);
        let inter = ix * iy;
        let union = self.area() + other.area() - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }
}

/// Why a `WxH` image size did not parse ([`parse_wxh_parts`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SizeError {
    /// No `x` between two parts.
    NotWxH,
    /// The width is not a whole number (the parser's message).
    BadWidth(String),
    /// The height is not a whole number (the parser's message).
    BadHeight(String),
    /// A side outside the allowed range.
    OutOfRange,
}

/// Parses an image size written `WxH` (`1280x720`; `X` also separates, spaces around the
/// numbers are allowed), each side a whole number in `sides`; the caller words the error.
pub fn parse_wxh_parts(text: &str, sides: std::ops::RangeInclusive<u32>) -> Result<(u32, u32), SizeError> {
    let (w, h) = text.split_once(['x', 'X']).ok_or(SizeError::NotWxH)?;
    let w: u32 = w.trim().parse().map_err(|e: std::num::ParseIntError| SizeError::BadWidth(e.to_string()))?;
    let h: u32 = h.trim().parse().map_err(|e: std::num::ParseIntError| SizeError::BadHeight(e.to_string()))?;
    if sides.contains(&w) && sides.contains(&h) {
        Ok((w, h))
    } else {
        Err(SizeError::OutOfRange)
    }
}

/// [`parse_wxh_parts`] with a one-line error that quotes the text.
pub fn parse_wxh(text: &str, sides: std::ops::RangeInclusive<u32>) -> Result<(u32, u32), String> {
    parse_wxh_parts(text, sides.clone()).map_err(|e| match e {
        SizeError::NotWxH => format!("`{text}`: expected WxH, e.g. 1280x720"),
        _ => format!("`{text}`: width and height must be whole numbers from {} to {}", sides.start(), sides.end()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_known_values() {
        let a = BBox::new(0.0, 0.0, 10.0, 10.0);
        assert_eq!(a.iou(&a), 1.0);
        let b = BBox::new(5.0, 0.0, 10.0, 10.0);
        assert!((a.iou(&b) - 50.0 / 150.0).abs() < 1e-12);
        assert_eq!(a.iou(&BBox::new(20.0, 20.0, 1.0, 1.0)), 0.0);
        assert_eq!(BBox::new(0.0, 0.0, 0.0, 0.0).iou(&BBox::new(0.0, 0.0, 0.0, 0.0)), 0.0);
    }

    #[test]
    fn sizes_parse_as_wxh() {
        assert_eq!(parse_wxh("1280x720", 1..=16384), Ok((1280, 720)));
        assert_eq!(parse_wxh(" 64 X 48 ", 16..=100), Ok((64, 48)));
        for bad in ["1280", "x720", "1280x", "-1x5", "1.5x2", "0x10", "20000x10", "axb"] {
            let e = parse_wxh(bad, 1..=16384).unwrap_err();
            assert!(e.starts_with(&format!("`{bad}`")), "{e}");
        }
        assert!(parse_wxh("8x8", 16..=100).unwrap_err().contains("from 16 to 100"));
    }

    proptest::proptest! {
        #[test]
        fn any_text_is_a_size_or_a_one_line_error(text in "\\PC{0,24}") {
            match parse_wxh(&text, 1..=4096) {
                Ok((w, h)) => proptest::prop_assert!((1..=4096).contains(&w) && (1..=4096).contains(&h)),
                Err(e) => proptest::prop_assert!(!e.contains('\n')),
            }
        }

        #[test]
        fn written_sizes_read_back(w in 1u32..=4096, h in 1u32..=4096) {
            proptest::prop_assert_eq!(parse_wxh(&format!("{w}x{h}"), 1..=4096), Ok((w, h)));
        }
    }
}
