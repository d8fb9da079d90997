//! The camera model: pinhole intrinsics, Brown–Conrady distortion and the pose of the ground
//! frame (metres, z up), with the mappings between image pixels and the ground plane.
//!
//! Conventions are the camera file's (OpenCV's, see `vibe_shared::formats::camera::HEADER`):
//! `x_cam = R x_world + t`, camera x right, y down, z along the optical axis; distortion acts on
//! normalised coordinates `(X/Z, Y/Z)`.
//!
//! Every mapping that can fail (a point behind the camera, a ray parallel to the ground, a pixel
//! outside the region where the lens model can be inverted) returns a [`CameraError`]; none panics.

use nalgebra::{Matrix2, Matrix3, Rotation3, Vector2, Vector3};
use vibe_shared::formats::camera::{CameraFile, Distortion, ImageSize, Intrinsics, Pose};
use vibe_shared::{BBox, GroundPoint, ImagePoint, RoadUserClass};

/// Convergence tolerance of [`Camera::undistort`] on normalised coordinates.
pub const UNDISTORT_TOLERANCE: f64 = 1e-12;

/// Most Newton steps [`Camera::undistort`] takes before giving up.
pub const UNDISTORT_MAX_ITERATIONS: usize = 50;

/// Rays closer than this to parallel with the ground plane (|d_z| of a unit ray) are refused.
pub const PARALLEL_TOLERANCE: f64 = 1e-9;

/// Why a camera mapping has no answer.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// The point is behind (or in the plane of) the camera.
    #[error("point is behind the camera (depth {depth:.3} m)")]
    BehindCamera {
        /// Depth along the optical axis, metres (≤ 0).
        depth: f64,
    },
    /// The viewing ray never meets the horizontal plane in front of the camera.
    #[error("viewing ray does not meet the ground plane at height {height_m} m in front of the camera")]
    ParallelToGround {
        /// Height of the plane that was asked for, metres.
        height_m: f64,
    },
    /// Undistortion did not converge (the pixel lies where the lens model folds over).
    #[error("undistortion did not converge at pixel ({u:.2}, {v:.2}) (outside the lens model's valid region)")]
    NoConvergence {
        /// Pixel u.
        u: f64,
        /// Pixel v.
        v: f64,
    },
    /// An input or the result was NaN or infinite.
    #[error("non-finite value in {0}")]
    NonFinite(&'static str),
}

/// A calibrated camera: image size, intrinsics, distortion and pose of the ground frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Size of the frames, pixels.
    pub image: ImageSize,
    /// Pinhole intrinsics, pixels.
    pub intrinsics: Intrinsics,
    /// Brown–Conrady coefficients (k1, k2, p1, p2, k3).
    pub distortion: Distortion,
    /// Rotation R, world (ground) to camera.
    pub rotation: Rotation3<f64>,
    /// Translation t, metres: the world origin in camera coordinates.
    pub translation: Vector3<f64>,
}

/// Where a box touches the ground, and at which height above the ground that image point lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxAnchor {
    /// Middle of the bottom edge at height 0 (the feet / tyres). Vibe's default: on PETS09-S2L1
    /// it gives the smaller ground error (see BENCHMARKS.md, "Calibration").
    BottomCentre,
    /// Box centre at half the class height (the paper's convention).
    CentreAtHalfHeight,
}

impl Camera {
    /// A camera looking from `centre` (world metres) with rotation R (world to camera).
    pub fn from_centre(
        image: ImageSize,
        intrinsics: Intrinsics,
        distortion: Distortion,
        rotation: Rotation3<f64>,
        centre: Vector3<f64>,
    ) -> Self {
        Self { image, intrinsics, distortion, rotation, translation: -(rotation * centre) }
    }

    /// The camera centre in world coordinates, −Rᵀt.
    pub fn centre(&self) -> Vector3<f64> {
        -(self.rotation.inverse() * self.translation)
    }

    /// The camera matrix K.
    pub fn k(&self) -> Matrix3<f64> {
        self.intrinsics.matrix()
    }

    /// A world point in camera coordinates.
    pub fn to_camera(&self, world: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * world + self.translation
    }

    /// Projects a world point (metres) to a pixel of the recorded, distorted image.
    pub fn project(&self, world: &Vector3<f64>) -> Result<ImagePoint, CameraError> {
        if !world.iter().all(|v| v.is_finite()) {
            return Err(CameraError::NonFinite("world point"));
        }
        let c = self.to_camera(world);
        if c.z <= 0.0 {
            return Err(CameraError::BehindCamera { depth: c.z });
        }
        let d = self.distort(Vector2::new(c.x / c.z, c.y / c.z));
        let p = self.normalised_to_pixel(d);
        if p.u.is_finite() && p.v.is_finite() {
            Ok(p)
        } else {
            Err(CameraError::NonFinite("projected pixel"))
        }
    }

    /// Projects a ground point at height `h` (metres) to a pixel.
    pub fn project_ground(&self, g: GroundPoint, h: f64) -> Result<ImagePoint, CameraError> {
        self.project(&Vector3::new(g.x, g.y, h))
    }

    /// Brown–Conrady distortion of normalised coordinates.
    pub fn distort(&self, n: Vector2<f64>) -> Vector2<f64> {
        distort(&self.distortion, n)
    }

    /// Pixel → ideal (undistorted) normalised coordinates `(X/Z, Y/Z)`.
    ///
    /// Newton's method on the distortion map from the distorted point, until the distorted
    /// estimate matches to [`UNDISTORT_TOLERANCE`]; an error where the lens model cannot be
    /// inverted (it folds over) or does not converge.
    pub fn undistort(&self, p: ImagePoint) -> Result<Vector2<f64>, CameraError> {
        if !(p.u.is_finite() && p.v.is_finite()) {
            return Err(CameraError::NonFinite("pixel"));
        }
        let k = &self.intrinsics;
        let target = Vector2::new((p.u - k.cx) / k.fx, (p.v - k.cy) / k.fy);
        if self.distortion.is_zero() {
            return Ok(target);
        }
        let mut x = target;
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let f = distort(&self.distortion, x) - target;
            if f.norm() <= UNDISTORT_TOLERANCE * (1.0 + target.norm()) {
                // Converged: polish with a few more Newton steps while they still help (quadratic
                // convergence takes the residual to rounding level, well below 1e-9 px).
                let (mut best, mut best_f) = (x, f.norm());
                for _ in 0..3 {
                    let Some(step) = distortion_jacobian(&self.distortion, best)
                        .lu()
                        .solve(&(distort(&self.distortion, best) - target))
                    else {
                        break;
                    };
                    let y = best - step;
                    let fy = (distort(&self.distortion, y) - target).norm();
                    if fy.is_nan() || fy >= best_f {
                        break;
                    }
                    (best, best_f) = (y, fy);
                }
                return if self.is_invertible_at(best) {
                    Ok(best)
                } else {
                    Err(CameraError::NoConvergence { u: p.u, v: p.v })
                };
            }
            let j = distortion_jacobian(&self.distortion, x);
            let Some(step) = j.lu().solve(&f) else {
                return Err(CameraError::NoConvergence { u: p.u, v: p.v });
            };
            // Damp steps that would jump far: Newton on a cubic can overshoot.
            let scale = (0.5 * (1.0 + x.norm()) / step.norm().max(f64::MIN_POSITIVE)).min(1.0);
            x -= step * scale;
            if !(x.x.is_finite() && x.y.is_finite()) {
                break;
            }
        }
        Err(CameraError::NoConvergence { u: p.u, v: p.v })
    }

    /// Whether the distortion map is locally invertible with a positive orientation at `n`
    /// (so the undistorted point found is the physical one, not a folded-over twin).
    pub fn is_invertible_at(&self, n: Vector2<f64>) -> bool {
        let j = distortion_jacobian(&self.distortion, n);
        let det = j.determinant();
        det > 0.0 && j[(0, 0)] > 0.0 && j[(1, 1)] > 0.0
    }

    /// The unit viewing ray of a pixel, in world coordinates (from [`centre`](Self::centre)).
    pub fn ray(&self, p: ImagePoint) -> Result<Vector3<f64>, CameraError> {
        let n = self.undistort(p)?;
        let cam = Vector3::new(n.x, n.y, 1.0);
        Ok((self.rotation.inverse() * cam).normalize())
    }

    /// Where the viewing ray of a pixel meets the horizontal plane `z = h` (metres).
    pub fn pixel_to_ground(&self, p: ImagePoint, h: f64) -> Result<GroundPoint, CameraError> {
        if !h.is_finite() {
            return Err(CameraError::NonFinite("height"));
        }
        let d = self.ray(p)?;
        let c = self.centre();
        if d.z.abs() < PARALLEL_TOLERANCE {
            return Err(CameraError::ParallelToGround { height_m: h });
        }
        let s = (h - c.z) / d.z;
        if s <= 0.0 {
            // The plane is behind the camera along this ray (the pixel is above the horizon).
            return Err(CameraError::ParallelToGround { height_m: h });
        }
        let g = c + d * s;
        if g.x.is_finite() && g.y.is_finite() {
            Ok(GroundPoint::new(g.x, g.y))
        } else {
            Err(CameraError::NonFinite("ground point"))
        }
    }

    /// The ground position of an object of `class` seen in box `b`, by `anchor`.
    pub fn box_to_ground(&self, b: &BBox, class: RoadUserClass, anchor: BoxAnchor) -> Result<GroundPoint, CameraError> {
        if ![b.x, b.y, b.w, b.h].iter().all(|v| v.is_finite()) {
            return Err(CameraError::NonFinite("box"));
        }
        match anchor {
            BoxAnchor::BottomCentre => self.pixel_to_ground(b.bottom_centre(), 0.0),
            BoxAnchor::CentreAtHalfHeight => self.pixel_to_ground(b.centre(), 0.5 * class.height_m()),
        }
    }

    /// Normalised (distorted) coordinates to a pixel.
    pub fn normalised_to_pixel(&self, d: Vector2<f64>) -> ImagePoint {
        let k = &self.intrinsics;
        ImagePoint::new(k.fx * d.x + k.cx, k.fy * d.y + k.cy)
    }

    /// The camera as a camera file (no residual report).
    pub fn to_file(&self) -> CameraFile {
        CameraFile {
            image: self.image,
            intrinsics: self.intrinsics,
            distortion: self.distortion,
            pose: Pose::from_matrix(self.rotation.matrix(), &self.translation),
            report: None,
        }
    }

    /// The camera of a camera file (which the reader has validated: R is a rotation to 1e-6;
    /// it is re-orthonormalised here).
    pub fn from_file(file: &CameraFile) -> Self {
        let r = Rotation3::from_matrix(&file.pose.rotation_matrix());
        Self {
            image: file.image,
            intrinsics: file.intrinsics,
            distortion: file.distortion,
            rotation: r,
            translation: file.pose.translation_vector(),
        }
    }
}

impl From<&CameraFile> for Camera {
    fn from(file: &CameraFile) -> Self {
        Camera::from_file(file)
    }
}

impl From<&Camera> for CameraFile {
    fn from(c: &Camera) -> Self {
        c.to_file()
    }
}

/// Brown–Conrady distortion of normalised coordinates (the camera file's formula).
pub fn distort(d: &Distortion, n: Vector2<f64>) -> Vector2<f64> {
    let (x, y) = (n.x, n.y);
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
    Vector2::new(
        x * radial + 2.0 * d.p1 * x * y + d.p2 * (r2 + 2.0 * x * x),
        y * radial + d.p1 * (r2 + 2.0 * y * y) + 2.0 * d.p2 * x * y,
    )
}

/// Jacobian of [`distort`] with respect to the normalised point.
pub fn distortion_jacobian(d: &Distortion, n: Vector2<f64>) -> Matrix2<f64> {
    let (x, y) = (n.x, n.y);
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
    // ∂radial/∂r2
    let dr = d.k1 + r2 * (2.0 * d.k2 + 3.0 * r2 * d.k3);
    let dxdx = radial + x * dr * 2.0 * x + 2.0 * d.p1 * y + d.p2 * 6.0 * x;
    let dxdy = x * dr * 2.0 * y + 2.0 * d.p1 * x + d.p2 * 2.0 * y;
    let dydx = y * dr * 2.0 * x + d.p1 * 2.0 * x + 2.0 * d.p2 * y;
    let dydy = radial + y * dr * 2.0 * y + d.p1 * 6.0 * y + 2.0 * d.p2 * x;
    Matrix2::new(dxdx, dxdy, dydx, dydy)
}

/// The largest undistorted radius (normalised) up to which the radial part of the lens model is
/// monotonic (d(r·radial)/dr > 0), searched up to `limit`.
pub fn monotonic_radius(d: &Distortion, limit: f64) -> f64 {
    let steps = 2000;
    for i in 1..=steps {
        let r = limit * i as f64 / steps as f64;
        let r2 = r * r;
        let slope = 1.0 + 3.0 * d.k1 * r2 + 5.0 * d.k2 * r2 * r2 + 7.0 * d.k3 * r2 * r2 * r2;
        if slope <= 0.0 {
            return limit * (i - 1) as f64 / steps as f64;
        }
    }
    limit
}

/// A rotation (world to camera) of a camera at yaw `yaw` (heading of the optical axis on the
/// ground, radians from +x towards +y) looking down by `tilt` radians below the horizon.
pub fn look_rotation(yaw: f64, tilt: f64) -> Rotation3<f64> {
    // Optical axis in the world, then camera x (right) horizontal, camera y (down) = z × x.
    let forward = Vector3::new(yaw.cos() * tilt.cos(), yaw.sin() * tilt.cos(), -tilt.sin());
    let right = Vector3::new(yaw.sin(), -yaw.cos(), 0.0);
    let down = forward.cross(&right);
    // Rows of R are the camera axes in world coordinates.
    let m = Matrix3::from_rows(&[right.transpose(), down.transpose(), forward.transpose()]);
    Rotation3::from_matrix_unchecked(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn camera(k1: f64, k2: f64, p1: f64, p2: f64, k3: f64) -> Camera {
        Camera::from_centre(
            ImageSize { width: 1280, height: 720 },
            Intrinsics { fx: 900.0, fy: 905.0, cx: 642.0, cy: 358.0 },
            Distortion { k1, k2, p1, p2, k3 },
            look_rotation(0.4, 35f64.to_radians()),
            Vector3::new(3.0, -2.0, 10.0),
        )
    }

    #[test]
    fn look_rotation_is_a_proper_rotation_looking_down() {
        let r = look_rotation(1.0, 0.5);
        let m = r.matrix();
        assert!((m.transpose() * m - Matrix3::identity()).abs().max() < 1e-12);
        assert!((m.determinant() - 1.0).abs() < 1e-12);
        let c = camera(0.0, 0.0, 0.0, 0.0, 0.0);
        // The principal ray hits the ground in front, at height / tan(tilt).
        let g = c.pixel_to_ground(ImagePoint::new(642.0, 358.0), 0.0).unwrap();
        let dist = ((g.x - 3.0).powi(2) + (g.y + 2.0).powi(2)).sqrt();
        assert!((dist - 10.0 / 35f64.to_radians().tan()).abs() < 1e-9, "{dist}");
    }

    #[test]
    fn errors_are_values() {
        let c = camera(-0.2, 0.0, 0.0, 0.0, 0.0);
        // behind the camera
        let behind = c.centre() - c.rotation.inverse() * Vector3::new(0.0, 0.0, 5.0);
        assert!(matches!(c.project(&behind), Err(CameraError::BehindCamera { .. })));
        // above the horizon: the ray never meets the ground in front
        assert!(c.pixel_to_ground(ImagePoint::new(642.0, -2000.0), 0.0).is_err());
        // a plane above the camera is behind it for downward rays
        assert!(matches!(
            c.pixel_to_ground(ImagePoint::new(642.0, 358.0), 20.0),
            Err(CameraError::ParallelToGround { .. })
        ));
        assert!(matches!(c.pixel_to_ground(ImagePoint::new(f64::NAN, 1.0), 0.0), Err(CameraError::NonFinite(_))));
        assert!(matches!(c.project(&Vector3::new(f64::INFINITY, 0.0, 0.0)), Err(CameraError::NonFinite(_))));
        // a horizontal camera: the principal ray is parallel to the ground
        let level = Camera { rotation: look_rotation(0.0, 0.0), ..c };
        assert!(matches!(
            level.pixel_to_ground(ImagePoint::new(642.0, 358.0), 0.0),
            Err(CameraError::ParallelToGround { .. })
        ));
        // far outside the lens model's valid region
        let strong = camera(-0.4, 0.0, 0.0, 0.0, 0.0);
        assert!(matches!(strong.undistort(ImagePoint::new(6000.0, 4000.0)), Err(CameraError::NoConvergence { .. })));
        let b = BBox::new(600.0, 300.0, f64::NAN, 80.0);
        assert!(c.box_to_ground(&b, RoadUserClass::Car, BoxAnchor::BottomCentre).is_err());
    }

    #[test]
    fn box_anchors_agree_for_an_upright_object() {
        let c = camera(0.0, 0.0, 0.0, 0.0, 0.0);
        let g = GroundPoint::new(12.0, 4.0);
        let h = RoadUserClass::Pedestrian.height_m();
        let foot = c.project_ground(g, 0.0).unwrap();
        let head = c.project_ground(g, h).unwrap();
        let b = BBox::from_corners(foot.u - 10.0, head.v, foot.u + 10.0, foot.v);
        let a = c.box_to_ground(&b, RoadUserClass::Pedestrian, BoxAnchor::BottomCentre).unwrap();
        assert!(a.distance(g) < 1e-9);
        // the box centre is not exactly the projection of the half-height point; close though
        let m = c.box_to_ground(&b, RoadUserClass::Pedestrian, BoxAnchor::CentreAtHalfHeight).unwrap();
        assert!(m.distance(g) < 0.2, "{}", m.distance(g));
    }

    #[test]
    fn camera_file_round_trip() {
        let c = camera(-0.1, 0.01, 1e-3, -1e-3, 0.001);
        let back = Camera::from_file(&c.to_file());
        assert!((back.rotation.matrix() - c.rotation.matrix()).abs().max() < 1e-12);
        assert_eq!(back.translation, c.translation);
        assert_eq!(back.distortion, c.distortion);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// pixel → undistort → distort → pixel, and pixel → ground → pixel, over the image, for
        /// lenses that stay invertible over it.
        #[test]
        fn round_trips_over_the_image(
            u in 0.0f64..1280.0, v in 0.0f64..720.0,
            k1 in -0.18f64..0.1, k2 in -0.01f64..0.05, p1 in -2e-3f64..2e-3, p2 in -2e-3f64..2e-3, k3 in -0.005f64..0.01,
            h in 0.0f64..3.0,
        ) {
            let c = camera(k1, k2, p1, p2, k3);
            let px = ImagePoint::new(u, v);
            let n = c.undistort(px).unwrap();
            let back = c.normalised_to_pixel(c.distort(n));
            prop_assert!((back.u - u).abs() < 1e-9 && (back.v - v).abs() < 1e-9, "{:?} vs {:?}", back, px);
            // Below the horizon only: pixel → ground at h → pixel.
            if let Ok(g) = c.pixel_to_ground(px, h) {
                let again = c.project_ground(g, h).unwrap();
                prop_assert!((again.u - u).abs() < 1e-9 && (again.v - v).abs() < 1e-9, "{:?} vs {:?}", again, px);
            }
        }

        /// A lens too strong for its image: every pixel either round-trips or is refused, never
        /// a wrong (folded-over) answer.
        #[test]
        fn strong_lens_round_trips_or_refuses(u in 0.0f64..1280.0, v in 0.0f64..720.0, k1 in -0.6f64..-0.2) {
            let c = camera(k1, 0.0, 0.0, 0.0, 0.0);
            if let Ok(n) = c.undistort(ImagePoint::new(u, v)) {
                let back = c.normalised_to_pixel(c.distort(n));
                prop_assert!((back.u - u).abs() < 1e-9 && (back.v - v).abs() < 1e-9);
                prop_assert!(c.is_invertible_at(n));
            }
        }

        /// ground → pixel → ground for ground points in view.
        #[test]
        fn ground_round_trip(x in -30.0f64..30.0, y in -30.0f64..30.0, k1 in -0.3f64..0.0) {
            let c = camera(k1, 0.0, 0.0, 0.0, 0.0);
            let g = GroundPoint::new(x, y);
            let cam = c.to_camera(&Vector3::new(x, y, 0.0));
            let physical = cam.z > 0.0 && c.is_invertible_at(Vector2::new(cam.x / cam.z, cam.y / cam.z));
            if let (true, Ok(p)) = (physical, c.project_ground(g, 0.0)) {
                let inside = p.u >= 0.0 && p.u <= 1280.0 && p.v >= 0.0 && p.v <= 720.0;
                if inside {
                    let back = c.pixel_to_ground(p, 0.0).unwrap();
                    prop_assert!(back.distance(g) < 1e-9 * (1.0 + g.x.hypot(g.y)), "{:?} vs {:?}", back, g);
                }
            }
        }
    }
}
