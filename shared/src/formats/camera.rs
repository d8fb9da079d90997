//! The camera file (TOML): image size, intrinsics, Brown–Conrady distortion, pose (R, t) and the
//! calibration solver's residual report. Human-readable and diffable; solved offline by the
//! trainer's calibration, deployed to the edge.
//!
//! ```toml
//! [image]
//! width = 1920
//! height = 1080
//!
//! [intrinsics]
//! fx = 1400.0
//! fy = 1400.0
//! cx = 960.0
//! cy = 540.0
//!
//! [distortion]        # optional; every coefficient defaults to 0
//! k1 = -0.12
//!
//! [pose]              # x_cam = R x_world + t
//! rotation = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
//! translation = [0.0, 0.0, 12.0]
//! ```
//!
//! The reader rejects unknown keys, non-finite numbers, non-positive sizes and focal lengths, and
//! a `rotation` that is not a proper rotation (orthonormal to 1e-6, determinant +1); errors name
//! the key and its line. The writer validates first and writes a comment header with the
//! conventions (see [`HEADER`]).

use crate::error::{FormatError, Result};
use crate::formats::config::{self, check_finite, check_positive, Validate, MEMORY};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// Largest allowed entry of |RᵀR − I| for a rotation to be accepted.
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-6;

/// The comment block written at the top of every camera file.
pub const HEADER: &str = "\
# vibe camera file
#
# Conventions (OpenCV's):
# - [image]: size in pixels of the frames this calibration belongs to.
# - [intrinsics]: pinhole K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels; u to the right,
#   v down, (0, 0) the centre of the top-left pixel.
# - [distortion]: Brown-Conrady (k1, k2, p1, p2, k3), applied to normalised camera coordinates
#   x = X/Z, y = Y/Z with r^2 = x^2 + y^2:
#     x' = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
#     y' = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y
#     u = fx x' + cx,  v = fy y' + cy
# - [pose]: world = the ground frame of the scene map, metres, x and y on the ground, z up.
#   rotation R (row-major) and translation t (metres) map world to camera:
#     x_cam = R x_world + t   (camera: x right, y down, z along the optical axis)
#   so the camera centre in the world is -R^T t.
# - [report]: residuals written by the calibration solver (pixels, and metres on the ground).
";

/// A camera file: everything needed to map pixels to the ground plane and back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFile {
    /// Size of the frames the calibration belongs to.
    pub image: ImageSize,
    /// Pinhole intrinsics in pixels.
    pub intrinsics: Intrinsics,
    /// Lens distortion; all zero (the default) for an ideal pinhole.
    #[serde(default)]
    pub distortion: Distortion,
    /// Extrinsics: world (ground) to camera.
    pub pose: Pose,
    /// Residuals of the calibration solve, if the file was written by the solver.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub report: Option<CalibrationReport>,
}

/// Image size in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageSize {
    /// Width in pixels (> 0).
    pub width: u32,
    /// Height in pixels (> 0).
    pub height: u32,
}

/// Pinhole intrinsics in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    /// Focal length along u, pixels (> 0).
    pub fx: f64,
    /// Focal length along v, pixels (> 0).
    pub fy: f64,
    /// Principal point u, pixels (may lie outside the image).
    pub cx: f64,
    /// Principal point v, pixels (may lie outside the image).
    pub cy: f64,
}

/// Brown–Conrady distortion coefficients in OpenCV's order (k1, k2, p1, p2, k3).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Distortion {
    /// Radial, r².
    pub k1: f64,
    /// Radial, r⁴.
    pub k2: f64,
    /// Tangential, first.
    pub p1: f64,
    /// Tangential, second.
    pub p2: f64,
    /// Radial, r⁶.
    pub k3: f64,
}

/// Extrinsics: `x_cam = R x_world + t`, world = ground frame (metres, z up).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    /// Row-major rotation R from world (ground) to camera.
    pub rotation: [[f64; 3]; 3],
    /// Translation t in metres (the world origin in camera coordinates).
    pub translation: [f64; 3],
}

/// What the calibration solver reports about its fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationReport {
    /// Root-mean-square reprojection error over the inlier landmarks, pixels.
    pub rms_px: f64,
    /// Root-mean-square ground-plane error over the inlier landmarks, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_ground_m: Option<f64>,
    /// Free text from the solver (method, warnings).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// One entry per landmark used in the solve.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub landmarks: Vec<LandmarkResidual>,
}

/// The residual of one landmark after the solve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandmarkResidual {
    /// The landmark's name in the landmarks CSV.
    pub name: String,
    /// Reprojection error, pixels.
    pub residual_px: f64,
    /// Ground-plane error (image point mapped to the ground vs. its map position), metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual_m: Option<f64>,
    /// Whether the solver kept the landmark (false: rejected as an outlier).
    pub inlier: bool,
}

impl Intrinsics {
    /// The camera matrix K.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }
}

impl Distortion {
    /// Whether every coefficient is zero (an ideal pinhole).
    pub fn is_zero(&self) -> bool {
        [self.k1, self.k2, self.p1, self.p2, self.k3].iter().all(|&c| c == 0.0)
    }
}

impl Pose {
    /// A pose from a rotation matrix and a translation vector.
    pub fn from_matrix(rotation: &Matrix3<f64>, translation: &Vector3<f64>) -> Self {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = rotation[(i, j)];
            }
        }
        Self { rotation: r, translation: [translation.x, translation.y, translation.z] }
    }

    /// R as a matrix.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        let r = &self.rotation;
        Matrix3::new(r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2])
    }

    /// t as a vector.
    pub fn translation_vector(&self) -> Vector3<f64> {
        Vector3::new(self.translation[0], self.translation[1], self.translation[2])
    }

    /// The camera centre in world coordinates, −Rᵀt.
    pub fn camera_centre(&self) -> Vector3<f64> {
        -(self.rotation_matrix().transpose() * self.translation_vector())
    }
}

impl CameraFile {
    /// Check every value (the reader and the writer both call this); errors name the key.
    pub fn validate(&self, source: &Path) -> Result<()> {
        let key = |k: &str, msg: String| FormatError::key(source, k, msg);
        if self.image.width == 0 {
            return Err(key("image.width", "must be > 0".into()));
        }
        if self.image.height == 0 {
            return Err(key("image.height", "must be > 0".into()));
        }
        let k = &self.intrinsics;
        check_positive(source, "intrinsics.fx", k.fx)?;
        check_positive(source, "intrinsics.fy", k.fy)?;
        check_finite(source, "intrinsics.cx", k.cx)?;
        check_finite(source, "intrinsics.cy", k.cy)?;
        let d = &self.distortion;
        for (name, v) in [("k1", d.k1), ("k2", d.k2), ("p1", d.p1), ("p2", d.p2), ("k3", d.k3)] {
            check_finite(source, &format!("distortion.{name}"), v)?;
        }
        for (i, row) in self.pose.rotation.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                check_finite(source, &format!("pose.rotation[{i}][{j}]"), v)?;
            }
        }
        for (i, &v) in self.pose.translation.iter().enumerate() {
            check_finite(source, &format!("pose.translation[{i}]"), v)?;
        }
        check_rotation(source, &self.pose.rotation_matrix())?;
        if let Some(report) = &self.report {
            check_non_negative(source, "report.rms_px", report.rms_px)?;
            if let Some(v) = report.rms_ground_m {
                check_non_negative(source, "report.rms_ground_m", v)?;
            }
            for (i, l) in report.landmarks.iter().enumerate() {
                if l.name.trim().is_empty() {
                    return Err(key(&format!("report.landmarks[{i}].name"), "empty landmark name".into()));
                }
                check_non_negative(source, &format!("report.landmarks[{i}].residual_px"), l.residual_px)?;
                if let Some(v) = l.residual_m {
                    check_non_negative(source, &format!("report.landmarks[{i}].residual_m"), v)?;
                }
            }
        }
        Ok(())
    }
}

impl Validate for CameraFile {
    fn validate(&self, source: &Path) -> Result<()> {
        CameraFile::validate(self, source)
    }
}

fn check_non_negative(source: &Path, key: &str, value: f64) -> Result<f64> {
    let v = check_finite(source, key, value)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(FormatError::key(source, key, format!("must be >= 0, got {v}")))
    }
}

/// Reject a matrix that is not a proper rotation (orthonormal to [`ORTHONORMAL_TOLERANCE`],
/// determinant +1).
fn check_rotation(source: &Path, r: &Matrix3<f64>) -> Result<()> {
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    let det = r.determinant();
    let orthonormal = err <= ORTHONORMAL_TOLERANCE; // false for NaN as well
    let proper = det > 0.0;
    if !orthonormal || !proper {
        let why = if orthonormal { " (a reflection)" } else { "" };
        return Err(FormatError::key(
            source,
            "pose.rotation",
            format!("rotation is not a rotation matrix (det {det:.6}, max |R^T R - I| = {err:.3e}){why}"),
        ));
    }
    Ok(())
}

/// Parse camera TOML text; errors name `source`, the line and the key.
pub fn parse_camera(text: &str, source: &Path) -> Result<CameraFile> {
    config::parse_toml_validated(text, source)
}

/// Read and validate a camera file.
pub fn read_camera(path: &Path) -> Result<CameraFile> {
    config::read_toml_validated(path)
}

/// Validate and render a camera file as commented TOML (errors are reported against
/// [`MEMORY`]).
pub fn format_camera(camera: &CameraFile) -> Result<String> {
    camera.validate(Path::new(MEMORY))?;
    Ok(render(camera))
}

/// Validate and write a camera file (through a temporary file renamed into place).
pub fn write_camera(path: &Path, camera: &CameraFile) -> Result<()> {
    camera.validate(path)?;
    super::text::write_text(path, &render(camera))
}

/// A TOML float that reads back to exactly `v`.
fn float(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 {
            "inf".into()
        } else {
            "-inf".into()
        }
    } else {
        // Debug prints the shortest representation that parses back to the same value, always
        // with a `.` or an exponent, which is a valid TOML float.
        format!("{v:?}")
    }
}

/// A TOML string literal (escapes quotes, newlines and control characters).
fn string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

fn render(c: &CameraFile) -> String {
    let mut s = String::from(HEADER);
    let _ = write!(
        s,
        "\n[image]\nwidth = {}\nheight = {}\n\n[intrinsics]\nfx = {}\nfy = {}\ncx = {}\ncy = {}\n",
        c.image.width,
        c.image.height,
        float(c.intrinsics.fx),
        float(c.intrinsics.fy),
        float(c.intrinsics.cx),
        float(c.intrinsics.cy),
    );
    let d = &c.distortion;
    let _ = write!(
        s,
        "\n[distortion]\nk1 = {}\nk2 = {}\np1 = {}\np2 = {}\nk3 = {}\n",
        float(d.k1),
        float(d.k2),
        float(d.p1),
        float(d.p2),
        float(d.k3)
    );
    s.push_str("\n[pose]\n# row-major, world (ground) -> camera\nrotation = [\n");
    for row in &c.pose.rotation {
        let _ = writeln!(s, "    [{}, {}, {}],", float(row[0]), float(row[1]), float(row[2]));
    }
    let t = &c.pose.translation;
    let _ = writeln!(s, "]\n# metres\ntranslation = [{}, {}, {}]", float(t[0]), float(t[1]), float(t[2]));
    if let Some(r) = &c.report {
        let _ = writeln!(s, "\n[report]\nrms_px = {}", float(r.rms_px));
        if let Some(v) = r.rms_ground_m {
            let _ = writeln!(s, "rms_ground_m = {}", float(v));
        }
        if let Some(note) = &r.note {
            let _ = writeln!(s, "note = {}", string(note));
        }
        for l in &r.landmarks {
            let _ = write!(
                s,
                "\n[[report.landmarks]]\nname = {}\nresidual_px = {}\n",
                string(&l.name),
                float(l.residual_px)
            );
            if let Some(v) = l.residual_m {
                let _ = writeln!(s, "residual_m = {}", float(v));
            }
            let _ = writeln!(s, "inlier = {}", l.inlier);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;
    use proptest::prelude::*;

    fn p() -> &'static Path {
        Path::new("cam.toml")
    }

    fn example() -> CameraFile {
        let r = Rotation3::from_euler_angles(2.0, 0.1, -0.4);
        CameraFile {
            image: ImageSize { width: 1920, height: 1080 },
            intrinsics: Intrinsics { fx: 1400.0, fy: 1401.5, cx: 960.2, cy: 539.7 },
            distortion: Distortion { k1: -0.12, k2: 0.03, p1: 1e-4, p2: -2e-4, k3: 0.0 },
            pose: Pose::from_matrix(r.matrix(), &Vector3::new(0.5, -1.0, 12.0)),
            report: Some(CalibrationReport {
                rms_px: 1.25,
                rms_ground_m: Some(0.08),
                note: Some("least squares + refinement".into()),
                landmarks: vec![
                    LandmarkResidual { name: "kerb NE".into(), residual_px: 0.9, residual_m: Some(0.05), inlier: true },
                    LandmarkResidual { name: "pole".into(), residual_px: 14.0, residual_m: None, inlier: false },
                ],
            }),
        }
    }

    /// The line of the first line of `text` that starts with `prefix`.
    fn line_of(text: &str, prefix: &str) -> usize {
        1 + text.lines().position(|l| l.trim_start().starts_with(prefix)).unwrap()
    }

    #[test]
    fn example_round_trips_with_header() {
        let c = example();
        let text = format_camera(&c).unwrap();
        assert!(text.starts_with("# vibe camera file"));
        assert!(text.contains("Brown-Conrady"));
        assert_eq!(parse_camera(&text, p()).unwrap(), c);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("camera.toml");
        write_camera(&path, &c).unwrap();
        assert_eq!(read_camera(&path).unwrap(), c);
    }

    #[test]
    fn minimal_file_defaults_distortion() {
        let text = "[image]\nwidth = 640\nheight = 480\n[intrinsics]\nfx = 500\nfy = 500\ncx = 320\ncy = 240\n\
                    [pose]\nrotation = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]\ntranslation = [0, 0, 10]\n";
        let c = parse_camera(text, p()).unwrap();
        assert!(c.distortion.is_zero());
        assert_eq!(c.report, None);
        assert_eq!(c.intrinsics.matrix()[(0, 2)], 320.0);
        assert_eq!(c.pose.camera_centre(), Vector3::new(0.0, 0.0, 10.0));
        let partial = text.replace("[pose]", "[distortion]\nk1 = -0.1\n[pose]");
        let c = parse_camera(&partial, p()).unwrap();
        assert_eq!(c.distortion, Distortion { k1: -0.1, ..Distortion::default() });
    }

    fn good_text() -> String {
        format_camera(&example()).unwrap()
    }

    fn assert_err(text: &str, line: usize, field: &str, needle: &str) {
        let e = parse_camera(text, p()).unwrap_err();
        assert_eq!(e.location.file, p(), "{e}");
        assert_eq!(e.location.line, Some(line), "{e}");
        assert_eq!(e.location.field.as_deref(), Some(field), "{e}");
        assert!(e.message.contains(needle), "{e}");
    }

    #[test]
    fn zero_sizes_and_focal_lengths_are_rejected() {
        let g = good_text();
        let t = g.replace("width = 1920", "width = 0");
        assert_err(&t, line_of(&t, "width ="), "image.width", "> 0");
        let t = g.replace("height = 1080", "height = -5");
        assert_err(&t, line_of(&t, "height ="), "image.height", "u32");
        let t = g.replace("fx = 1400.0", "fx = 0.0");
        assert_err(&t, line_of(&t, "fx ="), "intrinsics.fx", "> 0");
        let t = g.replace("fy = 1401.5", "fy = -3.0");
        assert_err(&t, line_of(&t, "fy ="), "intrinsics.fy", "> 0");
    }

    #[test]
    fn non_finite_values_are_rejected() {
        let g = good_text();
        let t = g.replace("cx = 960.2", "cx = nan");
        assert_err(&t, line_of(&t, "cx ="), "intrinsics.cx", "not finite");
        let t = g.replace("fx = 1400.0", "fx = inf");
        assert_err(&t, line_of(&t, "fx ="), "intrinsics.fx", "not finite");
        let t = g.replace("k2 = 0.03", "k2 = -inf");
        assert_err(&t, line_of(&t, "k2 ="), "distortion.k2", "not finite");
        let t = g.replace("translation = [0.5,", "translation = [nan,");
        assert_err(&t, line_of(&t, "translation ="), "pose.translation[0]", "not finite");
        let t = g.replace("rms_px = 1.25", "rms_px = nan");
        assert_err(&t, line_of(&t, "rms_px ="), "report.rms_px", "not finite");
        let t = g.replace("residual_px = 14.0", "residual_px = -1.0");
        assert_err(&t, line_of(&t, "residual_px = -1.0"), "report.landmarks[1].residual_px", ">= 0");
        // one rotation entry on its own line
        let rows: Vec<&str> = g.lines().filter(|l| l.starts_with("    [")).collect();
        let t = g.replace(rows[1], "    [nan, 0.0, 0.0],");
        assert_err(&t, line_of(&t, "[nan"), "pose.rotation[1][0]", "not finite");
    }

    fn with_rotation(r: [[f64; 3]; 3]) -> String {
        let mut c = example();
        c.pose.rotation = r;
        render(&c)
    }

    #[test]
    fn rotation_must_be_a_rotation() {
        let t = with_rotation([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]);
        assert_err(&t, line_of(&t, "rotation ="), "pose.rotation", "det -1");
        let t = with_rotation([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.001]]);
        assert_err(&t, line_of(&t, "rotation ="), "pose.rotation", "not a rotation matrix");
        let t = with_rotation([[0.0; 3]; 3]);
        assert_err(&t, line_of(&t, "rotation ="), "pose.rotation", "not a rotation matrix");
        // within tolerance is fine
        let t = with_rotation([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0 + 1e-8]]);
        assert!(parse_camera(&t, p()).is_ok());
        // wrong shape is a type error on the key
        let g = good_text();
        let t = g.replace("translation = [0.5, -1.0, 12.0]", "translation = [0.5, -1.0]");
        let e = parse_camera(&t, p()).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("pose.translation"), "{e}");
        assert_eq!(e.location.line, Some(line_of(&t, "translation =")));
    }

    #[test]
    fn unknown_and_missing_keys_are_named() {
        let g = good_text();
        let t = g.replace("cy = 539.7", "cy = 539.7\nskew = 0.0");
        assert_err(&t, line_of(&t, "skew"), "intrinsics.skew", "unknown field");
        let t = g.replace("k3 = 0.0", "k4 = 0.0");
        assert_err(&t, line_of(&t, "k4"), "distortion.k4", "unknown field");
        let t = g.replace("fy = 1401.5\n", "");
        assert_err(&t, line_of(&t, "[intrinsics]"), "intrinsics.fy", "missing field");
        let t = g.replace("inlier = false", "");
        let e = parse_camera(&t, p()).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("report.landmarks[1].inlier"), "{e}");
        let e = parse_camera("", p()).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("image"));
        assert!(write_camera(Path::new("/nonexistent/dir/c.toml"), &example()).is_err());
    }

    #[test]
    fn writer_refuses_invalid_cameras() {
        let mut c = example();
        c.intrinsics.fx = f64::NAN;
        let e = format_camera(&c).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("intrinsics.fx"));
        let mut c = example();
        if let Some(r) = c.report.as_mut() {
            r.landmarks[0].name = " ".into();
        }
        let e = format_camera(&c).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("report.landmarks[0].name"));
    }

    #[test]
    fn awkward_strings_round_trip() {
        let mut c = example();
        if let Some(r) = c.report.as_mut() {
            r.note = Some("line 1\nline \"2\"\t\\ \u{0}\u{1}\u{7f}\r\r\n ''' \"\"\" é \u{2028}".into());
            r.landmarks[0].name = "a]\n[b = \"c\"".into();
        }
        let text = format_camera(&c).unwrap();
        assert_eq!(parse_camera(&text, p()).unwrap(), c);
    }

    fn finite() -> impl Strategy<Value = f64> {
        prop_oneof![-1e4f64..1e4, -1e-3f64..1e-3, Just(0.0), Just(-0.0)]
    }

    fn camera() -> impl Strategy<Value = CameraFile> {
        let image = (1u32..=u32::MAX, 1u32..=u32::MAX).prop_map(|(width, height)| ImageSize { width, height });
        let intrinsics =
            (1e-3f64..1e5, 1e-3f64..1e5, finite(), finite()).prop_map(|(fx, fy, cx, cy)| Intrinsics { fx, fy, cx, cy });
        let distortion = (finite(), finite(), finite(), finite(), finite())
            .prop_map(|(k1, k2, p1, p2, k3)| Distortion { k1, k2, p1, p2, k3 });
        let pose = (prop::array::uniform3(-4.0f64..4.0), prop::array::uniform3(-1e3f64..1e3)).prop_map(|(axis, t)| {
            let r = Rotation3::from_scaled_axis(Vector3::new(axis[0], axis[1], axis[2]));
            Pose::from_matrix(r.matrix(), &Vector3::new(t[0], t[1], t[2]))
        });
        let landmark = ("\\PC{1,12}", 0.0f64..100.0, prop::option::of(0.0f64..10.0), any::<bool>()).prop_map(
            |(name, residual_px, residual_m, inlier)| LandmarkResidual {
                name: format!("L{name}"),
                residual_px,
                residual_m,
                inlier,
            },
        );
        let report = prop::option::of(
            (
                0.0f64..50.0,
                prop::option::of(0.0f64..5.0),
                prop::option::of("\\PC{0,30}"),
                prop::collection::vec(landmark, 0..5),
            )
                .prop_map(|(rms_px, rms_ground_m, note, landmarks)| CalibrationReport {
                    rms_px,
                    rms_ground_m,
                    note,
                    landmarks,
                }),
        );
        (image, intrinsics, distortion, pose, report).prop_map(|(image, intrinsics, distortion, pose, report)| {
            CameraFile { image, intrinsics, distortion, pose, report }
        })
    }

    proptest! {
        #[test]
        fn write_then_read_is_identity(c in camera()) {
            let text = format_camera(&c).unwrap();
            let back = parse_camera(&text, p()).unwrap();
            prop_assert_eq!(back, c);
        }

        #[test]
        fn arbitrary_text_never_panics(text in "\\PC{0,300}") {
            let _ = parse_camera(&text, p());
        }

        #[test]
        fn mutated_files_never_panic(c in camera(), at in any::<prop::sample::Index>(), junk in "[\\[\\]=\"a-z0-9., \n-]{0,8}") {
            let text = format_camera(&c).unwrap();
            let mut cut = at.index(text.len() + 1);
            while !text.is_char_boundary(cut) { cut -= 1; }
            let mutated = format!("{}{}{}", &text[..cut], junk, &text[cut..]);
            let _ = parse_camera(&mutated, p());
            let _ = parse_camera(&text[..cut], p());
        }
    }
}
