//! Landmarks CSV: named points seen in the image and known on the map, the input of the camera
//! calibration. Easy to make by hand from a satellite image.
//!
//! Two forms, told apart by the header:
//! - `name,u,v,x,y`: image pixel (`u` right, `v` down) and map position in metres;
//! - `name,u,v,px,py`: image pixel and a pixel of a top-down satellite image, converted to map
//!   metres on load with a [`SatelliteFrame`] (reading this form without one is an error).
//!
//! Whitespace around fields is ignored; blank lines are skipped. The reader rejects, naming the
//! line and the column: a header other than these five columns, a row with another number of
//! fields, an empty name, a name used twice, a non-numeric, NaN or infinite number. A file
//! without a header or without rows is an error. Fewer than the four landmarks a calibration
//! needs is *not* an error here: the solver decides what it can do with them.

use super::csv_text::{check_header, push_csv_field, push_display, read_text, write_text, CsvInput, FirstSeen};
use crate::error::{parse_finite, FormatError, Result};
use crate::{GroundPoint, ImagePoint};
use std::path::Path;

/// The header of the metres form.
pub const COLUMNS: [&str; 5] = ["name", "u", "v", "x", "y"];

/// The header of the satellite form.
pub const SATELLITE_COLUMNS: [&str; 5] = ["name", "u", "v", "px", "py"];

/// A point known both in the image and on the map.
#[derive(Debug, Clone, PartialEq)]
pub struct Landmark {
    /// A unique, non-empty name (trimmed of surrounding whitespace on read).
    pub name: String,
    /// Where it is in the camera image, in pixels.
    pub image: ImagePoint,
    /// Where it is on the map, in metres.
    pub ground: GroundPoint,
}

/// How the pixels of a top-down satellite image map to the map frame (metres, y up).
///
/// With `(dx, dy) = (px − ox, py − oy)` and `θ = rotation_rad`:
///
/// ```text
/// x = mpp · ( dx·cosθ − dy·sinθ)
/// y = mpp · (−dx·sinθ − dy·cosθ)
/// ```
///
/// That is: the pixel `origin_px` is the map origin; with `θ = 0` map x points along the image's
/// +px (right) and map y points up the image (along −py); a positive `θ` turns the map axes
/// counter-clockwise as seen on the image (θ = π/2: map x points up the image, map y to the left).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SatelliteFrame {
    /// Ground size of one satellite pixel, in metres (> 0).
    pub metres_per_pixel: f64,
    /// The satellite pixel `(px, py)` at the map origin.
    pub origin_px: (f64, f64),
    /// Angle from the satellite image's +px axis to the map's +x axis, counter-clockwise, radians.
    pub rotation_rad: f64,
}

impl SatelliteFrame {
    /// The map point of a satellite pixel.
    pub fn to_ground(&self, px: f64, py: f64) -> GroundPoint {
        let (s, c) = self.rotation_rad.sin_cos();
        let (dx, dy) = (px - self.origin_px.0, py - self.origin_px.1);
        let m = self.metres_per_pixel;
        GroundPoint::new(m * (dx * c - dy * s), m * (-dx * s - dy * c))
    }

    /// The satellite pixel of a map point (the inverse of [`to_ground`](Self::to_ground)).
    pub fn to_pixel(&self, p: GroundPoint) -> (f64, f64) {
        let (s, c) = self.rotation_rad.sin_cos();
        let m = self.metres_per_pixel;
        (self.origin_px.0 + (p.x * c - p.y * s) / m, self.origin_px.1 + (-p.x * s - p.y * c) / m)
    }

    /// Check that the numbers are finite and `metres_per_pixel` > 0; errors name the field and
    /// `source`, the file being read with this frame.
    pub fn validate(&self, source: &Path) -> Result<()> {
        let m = self.metres_per_pixel;
        if !(m.is_finite() && m > 0.0) {
            return Err(FormatError::key(source, "metres_per_pixel", format!("must be finite and > 0, found {m}")));
        }
        for (name, v) in
            [("origin_px", self.origin_px.0), ("origin_px", self.origin_px.1), ("rotation_rad", self.rotation_rad)]
        {
            if !v.is_finite() {
                return Err(FormatError::key(source, name, format!("not finite: {v}")));
            }
        }
        Ok(())
    }
}

/// Read and validate a landmarks file in the metres form (`name,u,v,x,y`).
pub fn read_landmarks(path: &Path) -> Result<Vec<Landmark>> {
    parse_landmarks(&read_text(path)?, path)
}

/// Read and validate a landmarks file in either form; the satellite form is converted with
/// `frame`.
pub fn read_landmarks_satellite(path: &Path, frame: &SatelliteFrame) -> Result<Vec<Landmark>> {
    parse_landmarks_satellite(&read_text(path)?, path, frame)
}

/// Parse and validate landmarks CSV in the metres form; the satellite form is an error here (it
/// needs a [`SatelliteFrame`]: use [`parse_landmarks_satellite`]). `source` names the text in errors.
pub fn parse_landmarks(text: &str, source: &Path) -> Result<Vec<Landmark>> {
    parse(text, source, None)
}

/// Parse and validate landmarks CSV in either form, picked from the header; `px,py` are converted
/// to map metres with `frame` (which is validated first).
pub fn parse_landmarks_satellite(text: &str, source: &Path, frame: &SatelliteFrame) -> Result<Vec<Landmark>> {
    frame.validate(source)?;
    parse(text, source, Some(frame))
}

fn parse(text: &str, source: &Path, frame: Option<&SatelliteFrame>) -> Result<Vec<Landmark>> {
    let mut input = CsvInput::new(text, source);
    let header = input.header()?;
    let satellite = header.names.get(3).is_some_and(|n| n == SATELLITE_COLUMNS[3]);
    let columns = if satellite { &SATELLITE_COLUMNS } else { &COLUMNS };
    check_header(source, &header, columns)?;
    if let Some(extra) = header.names.get(columns.len()) {
        return Err(FormatError::field(
            source,
            header.line,
            extra.clone(),
            format!("unexpected column `{extra}` (the header must be `{}`)", columns.join(",")),
        ));
    }
    let frame =
        match (satellite, frame) {
            (false, _) => None,
            (true, Some(f)) => Some(f),
            (true, None) => return Err(FormatError::field(
                source,
                header.line,
                SATELLITE_COLUMNS[3],
                "satellite pixels (px,py) need a satellite frame (metres per pixel, origin, rotation) to convert them",
            )),
        };

    let mut landmarks = Vec::new();
    let mut seen = FirstSeen::new();
    input.for_each_record(columns.len(), |line, record| {
        // The caller checked the field count, so `get` always finds the five columns.
        let field = |i: usize| record.get(i).unwrap_or_default();
        let number = |i: usize| parse_finite(source, line, columns[i], field(i));
        let name = field(0);
        if name.is_empty() {
            return Err(FormatError::field(source, line, columns[0], "empty name"));
        }
        if let Err(first) = seen.insert(name.to_string(), line) {
            return Err(FormatError::field(source, line, columns[0], format!("name {name:?} also on line {first}")));
        }
        let image = ImagePoint::new(number(1)?, number(2)?);
        let (a, b) = (number(3)?, number(4)?);
        let ground = match frame {
            None => GroundPoint::new(a, b),
            Some(f) => {
                let g = f.to_ground(a, b);
                if !(g.x.is_finite() && g.y.is_finite()) {
                    return Err(FormatError::field(
                        source,
                        line,
                        columns[3],
                        "map position is not finite after conversion",
                    ));
                }
                g
            }
        };
        landmarks.push(Landmark { name: name.to_string(), image, ground });
        Ok(())
    })?;
    if landmarks.is_empty() {
        return Err(FormatError::file(source, "no rows (a header alone is not a landmarks file)"));
    }
    Ok(landmarks)
}

/// Validate and write a landmarks file in the metres form. Nothing is written when the landmarks
/// would not read back (an empty or repeated name, a non-finite number, none at all).
pub fn write_landmarks(path: &Path, landmarks: &[Landmark]) -> Result<()> {
    let text = format_landmarks(landmarks);
    parse_landmarks(&text, path)?;
    write_text(path, &text)
}

/// The CSV text of landmarks in the metres form, numbers in the shortest text that reads back to
/// the same value.
pub fn format_landmarks(landmarks: &[Landmark]) -> String {
    let mut out = COLUMNS.join(",");
    out.push('\n');
    for l in landmarks {
        push_csv_field(&mut out, &l.name);
        push_display(&mut out, format_args!(",{},{},{},{}\n", l.image.u, l.image.v, l.ground.x, l.ground.y));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::csv_text::test_support::{finite, mutated};
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::FRAC_PI_2;

    fn parse(text: &str) -> Result<Vec<Landmark>> {
        parse_landmarks(text, Path::new("lm.csv"))
    }

    fn err(text: &str) -> FormatError {
        match parse(text) {
            Ok(l) => panic!("expected an error, read {l:?}"),
            Err(e) => e,
        }
    }

    fn assert_at(e: &FormatError, line: Option<usize>, field: Option<&str>) {
        assert_eq!(e.location.file, Path::new("lm.csv"), "{e}");
        assert_eq!(e.location.line, line, "{e}");
        assert_eq!(e.location.field.as_deref(), field, "{e}");
    }

    const FRAME: SatelliteFrame =
        SatelliteFrame { metres_per_pixel: 0.5, origin_px: (100.0, 200.0), rotation_rad: 0.0 };

    #[test]
    fn reads_the_metres_form() {
        let l = parse("name,u,v,x,y\n pole A ,10,20,1.5,-2\n\n\"kerb, north\",30,40,3,4\nc,1,2,3,4\n").unwrap();
        assert_eq!(l.len(), 3); // fewer than four is fine here
        assert_eq!(
            l[0],
            Landmark { name: "pole A".into(), image: ImagePoint::new(10.0, 20.0), ground: GroundPoint::new(1.5, -2.0) }
        );
        assert_eq!(l[1].name, "kerb, north");
        assert_eq!(parse(&format_landmarks(&l)).unwrap(), l);
    }

    #[test]
    fn satellite_axes() {
        let text = "name,u,v,px,py\no,0,0,100,200\nright,0,0,110,200\nup,0,0,100,190\n";
        let l = parse_landmarks_satellite(text, Path::new("lm.csv"), &FRAME).unwrap();
        assert_eq!(l[0].ground, GroundPoint::new(0.0, 0.0));
        assert_eq!(l[1].ground, GroundPoint::new(5.0, 0.0)); // +px → +x
        assert_eq!(l[2].ground, GroundPoint::new(0.0, 5.0)); // −py (up the image) → +y
                                                             // rotated a quarter turn: map x points up the image, map y to the left
        let turned = SatelliteFrame { rotation_rad: FRAC_PI_2, ..FRAME };
        let up = turned.to_ground(100.0, 190.0);
        assert!((up.x - 5.0).abs() < 1e-12 && up.y.abs() < 1e-12, "{up:?}");
        let left = turned.to_ground(90.0, 200.0);
        assert!(left.x.abs() < 1e-12 && (left.y - 5.0).abs() < 1e-12, "{left:?}");
        // the metres form reads the same with a frame
        let m = parse_landmarks_satellite("name,u,v,x,y\na,1,2,3,4\n", Path::new("lm.csv"), &FRAME).unwrap();
        assert_eq!(m[0].ground, GroundPoint::new(3.0, 4.0));
    }

    #[test]
    fn satellite_form_needs_a_frame() {
        let e = err("name,u,v,px,py\na,1,2,3,4\n");
        assert_at(&e, Some(1), Some("px"));
        let bad = SatelliteFrame { metres_per_pixel: 0.0, ..FRAME };
        let e = parse_landmarks_satellite("name,u,v,px,py\na,1,2,3,4\n", Path::new("lm.csv"), &bad).unwrap_err();
        assert_at(&e, None, Some("metres_per_pixel"));
        let bad = SatelliteFrame { rotation_rad: f64::NAN, ..FRAME };
        assert!(bad.validate(Path::new("lm.csv")).is_err());
        let huge = SatelliteFrame { metres_per_pixel: 1e300, ..FRAME };
        let e = parse_landmarks_satellite("name,u,v,px,py\na,1,2,1e300,4\n", Path::new("lm.csv"), &huge).unwrap_err();
        assert_at(&e, Some(2), Some("px"));
    }

    #[test]
    fn header_errors_name_the_column() {
        assert_at(&err("name,u,v,x\na,1,2,3\n"), Some(1), Some("y"));
        assert_at(&err("name,v,u,x,y\na,1,2,3,4\n"), Some(1), Some("u"));
        assert_at(&err("id,u,v,x,y\na,1,2,3,4\n"), Some(1), Some("name"));
        assert_at(&err("name,u,v,x,y,z\na,1,2,3,4,5\n"), Some(1), Some("z"));
        assert_at(&err("name,u,v,px,y\na,1,2,3,4\n"), Some(1), Some("py"));
    }

    #[test]
    fn wrong_field_count() {
        let e = err("name,u,v,x,y\na,1,2,3,4\nb,1,2,3\n");
        assert_at(&e, Some(3), None);
        let e = err("name,u,v,x,y\na,1,2,3,4\n\nb,1,2,3,4,5\n");
        assert_at(&e, Some(4), None);
    }

    #[test]
    fn bad_numbers_name_the_field() {
        for (row, field) in
            [("b,x,2,3,4", "u"), ("b,1,NaN,3,4", "v"), ("b,1,2,inf,4", "x"), ("b,1,2,3,-inf", "y"), ("b,1,2,3,", "y")]
        {
            assert_at(&err(&format!("name,u,v,x,y\na,1,2,3,4\n{row}\n")), Some(3), Some(field));
        }
        let text = "name,u,v,px,py\na,1,2,3,nan\n";
        let e = parse_landmarks_satellite(text, Path::new("lm.csv"), &FRAME).unwrap_err();
        assert_at(&e, Some(2), Some("py"));
    }

    #[test]
    fn names_must_be_present_and_unique() {
        assert_at(&err("name,u,v,x,y\n ,1,2,3,4\n"), Some(2), Some("name"));
        let e = err("name,u,v,x,y\na,1,2,3,4\nb,1,2,3,4\n a ,5,6,7,8\n");
        assert_at(&e, Some(4), Some("name"));
        assert!(e.message.contains("line 2"), "{e}");
    }

    #[test]
    fn empty_and_header_only_files() {
        assert_at(&err(""), None, None);
        assert!(err("\n").message.contains("empty file"));
        let e = err("name,u,v,x,y\n");
        assert_at(&e, None, None);
        assert!(e.message.contains("no rows"), "{e}");
    }

    #[test]
    fn write_and_read_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("lm.csv");
        let l = vec![Landmark {
            name: "a\"b".into(),
            image: ImagePoint::new(1.0, 2.0),
            ground: GroundPoint::new(3.0, 4.0),
        }];
        write_landmarks(&path, &l).unwrap();
        assert_eq!(read_landmarks(&path).unwrap(), l);
        let dup = vec![l[0].clone(), l[0].clone()];
        let e = write_landmarks(&dir.path().join("dup.csv"), &dup).unwrap_err();
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(3), Some("name")));
        assert!(!dir.path().join("dup.csv").exists());

        std::fs::write(&path, "name,u,v,px,py\na,0,0,102,200\n").unwrap();
        assert!(read_landmarks(&path).is_err());
        assert_eq!(read_landmarks_satellite(&path, &FRAME).unwrap()[0].ground, GroundPoint::new(1.0, 0.0));
    }

    // ---- property tests ----

    fn landmarks() -> impl Strategy<Value = Vec<Landmark>> {
        // names without surrounding whitespace (the reader trims them); commas, quotes, breaks allowed
        let name = "[a-zA-Z0-9_,\"#-]([a-zA-Z0-9 _,\"\n#-]{0,10}[a-zA-Z0-9_,\"#-])?";
        prop::collection::hash_set(name, 1..20).prop_flat_map(|names| {
            names
                .into_iter()
                .map(|name| {
                    [finite(), finite(), finite(), finite()].prop_map(move |[u, v, x, y]| Landmark {
                        name: name.clone(),
                        image: ImagePoint::new(u, v),
                        ground: GroundPoint::new(x, y),
                    })
                })
                .collect::<Vec<_>>()
        })
    }

    fn frame() -> impl Strategy<Value = SatelliteFrame> {
        (1e-3..10.0f64, -1e4..1e4f64, -1e4..1e4f64, -7.0..7.0f64).prop_map(|(m, ox, oy, r)| SatelliteFrame {
            metres_per_pixel: m,
            origin_px: (ox, oy),
            rotation_rad: r,
        })
    }

    proptest! {
        #[test]
        fn write_then_read_is_the_identity(l in landmarks()) {
            prop_assert_eq!(parse(&format_landmarks(&l)).unwrap(), l);
        }

        #[test]
        fn satellite_conversion_is_a_scaled_isometry(
            f in frame(),
            a in (-1e4..1e4f64, -1e4..1e4f64),
            b in (-1e4..1e4f64, -1e4..1e4f64),
        ) {
            let (ga, gb) = (f.to_ground(a.0, a.1), f.to_ground(b.0, b.1));
            let pixels = (a.0 - b.0).hypot(a.1 - b.1);
            prop_assert!((ga.distance(gb) - f.metres_per_pixel * pixels).abs() < 1e-6 * (1.0 + ga.distance(gb)));
            let back = f.to_pixel(ga);
            prop_assert!((back.0 - a.0).abs() < 1e-6 && (back.1 - a.1).abs() < 1e-6);
            // y up: a pixel further down the image is further towards −y once the rotation is undone
            let r = SatelliteFrame { rotation_rad: 0.0, ..f };
            prop_assert!(r.to_ground(a.0, a.1 + 1.0).y < r.to_ground(a.0, a.1).y);
        }

        #[test]
        fn arbitrary_text_never_panics(s in any::<String>()) {
            let _ = parse(&s);
            let _ = parse(&format!("name,u,v,x,y\n{s}"));
            let _ = parse_landmarks_satellite(&format!("name,u,v,px,py\n{s}"), Path::new("lm.csv"), &FRAME);
        }

        #[test]
        fn mutated_files_never_panic(s in landmarks().prop_flat_map(|l| mutated(format_landmarks(&l)))) {
            let _ = parse(&s);
            let _ = parse_landmarks_satellite(&s.replacen("x,y", "px,py", 1), Path::new("lm.csv"), &FRAME);
        }
    }
}
