//! Synthetic traffic cameras with known truth, and landmarks seen by them (with pixel noise and
//! wrong landmarks): the fixtures of the solve's tests and of the calibration benchmark.

use crate::camera::{look_rotation, Camera};
use crate::solve::Calibration;
use nalgebra::{Vector2, Vector3};
use vibe_shared::formats::camera::{Distortion, ImageSize, Intrinsics};
use vibe_shared::formats::landmarks::Landmark;
use vibe_shared::rng::SplitMix64;
use vibe_shared::{GroundPoint, ImagePoint};

/// Ground points farther than this from the camera's foot are not used (metres).
pub const RANGE_M: f64 = 50.0;

/// The smallest slope d r_d / d r a synthetic lens keeps over its image (k1 is clamped to it).
pub const MIN_LENS_SLOPE: f64 = 0.2;

/// What a synthetic scene looks like.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneSpec {
    /// Camera height above the ground, metres.
    pub height_m: f64,
    /// Optical axis below the horizon, degrees.
    pub tilt_deg: f64,
    /// Focal length, pixels.
    pub focal_px: f64,
    /// Radial k1 as asked (clamped where the lens would fold inside the image).
    pub k1: f64,
    /// Image size.
    pub image: ImageSize,
    /// Number of landmarks.
    pub landmarks: usize,
    /// Pixel noise, σ per axis.
    pub noise_px: f64,
    /// Fraction of landmarks given a wrong map position.
    pub wrong_fraction: f64,
    /// Seed of everything random in the scene.
    pub seed: u64,
}

/// A synthetic scene: the true camera, the landmarks, and test points for the ground error.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The true camera.
    pub truth: Camera,
    /// Landmarks as a person would mark them (noisy, some wrong).
    pub landmarks: Vec<Landmark>,
    /// Names of the landmarks given a wrong map position.
    pub wrong: Vec<String>,
    /// Ground points in view within [`RANGE_M`], with their exact pixels.
    pub test_points: Vec<(ImagePoint, GroundPoint)>,
}

/// The largest |k1| for which a lens of focal `f` stays monotonic (slope ≥ [`MIN_LENS_SLOPE`])
/// out to the corners of `image`.
pub fn max_k1_magnitude(f: f64, image: ImageSize) -> f64 {
    let rd = (image.width as f64 / 2.0).hypot(image.height as f64 / 2.0) / f;
    // With slope 1 + 3 k1 r² = s at the corner's undistorted radius r: r_d = r (1 − (1 − s)/3).
    let shrink = 1.0 - (1.0 - MIN_LENS_SLOPE) / 3.0;
    let r = rd / shrink;
    (1.0 - MIN_LENS_SLOPE) / (3.0 * r * r)
}

/// The true camera of a spec (yaw fixed, camera above the origin).
pub fn truth_camera(spec: &SceneSpec) -> Camera {
    let k1 = -spec.k1.abs().min(max_k1_magnitude(spec.focal_px, spec.image));
    let (w, h) = (spec.image.width as f64, spec.image.height as f64);
    Camera::from_centre(
        spec.image,
        Intrinsics { fx: spec.focal_px, fy: spec.focal_px, cx: 0.5 * w - 0.5, cy: 0.5 * h - 0.5 },
        Distortion { k1, ..Distortion::default() },
        look_rotation(0.7, spec.tilt_deg.to_radians()),
        Vector3::new(0.0, 0.0, spec.height_m),
    )
}

/// A ground point seen at pixel `p` within range, or `None`.
fn seen(c: &Camera, p: ImagePoint) -> Option<GroundPoint> {
    let g = c.pixel_to_ground(p, 0.0).ok()?;
    let foot = c.centre();
    (Vector2::new(g.x - foot.x, g.y - foot.y).norm() <= RANGE_M).then_some(g)
}

/// A random pixel of the image with a 2 % margin.
fn random_pixel(rng: &mut SplitMix64, image: ImageSize) -> ImagePoint {
    let (w, h) = (image.width as f64, image.height as f64);
    ImagePoint::new(rng.range(0.02 * w, 0.98 * w), rng.range(0.02 * h, 0.98 * h))
}

/// Builds the scene of a spec.
pub fn scene(spec: &SceneSpec) -> Scene {
    scene_in_window(spec, (0.0, 0.0, 1.0, 1.0))
}

/// Builds the scene of a spec with its landmarks only inside a window of the image
/// (`(u0, v0, u1, v1)` as fractions of its width and height): landmarks clicked in one part of
/// the view, the rest of it left to extrapolation. Test points cover the whole view as in
/// [`scene`].
pub fn scene_in_window(spec: &SceneSpec, window: (f64, f64, f64, f64)) -> Scene {
    let truth = truth_camera(spec);
    let mut rng = SplitMix64::new(spec.seed);
    let mut landmarks = Vec::new();
    let mut tries = 0;
    let (w, h) = (spec.image.width as f64, spec.image.height as f64);
    let inside =
        |p: ImagePoint| (window.0 * w..=window.2 * w).contains(&p.u) && (window.1 * h..=window.3 * h).contains(&p.v);
    while landmarks.len() < spec.landmarks && tries < 100_000 {
        tries += 1;
        let p = random_pixel(&mut rng, spec.image);
        if !inside(p) {
            continue;
        }
        let Some(g) = seen(&truth, p) else { continue };
        let noisy = ImagePoint::new(p.u + spec.noise_px * rng.normal(), p.v + spec.noise_px * rng.normal());
        landmarks.push(Landmark { name: format!("L{:02}", landmarks.len() + 1), image: noisy, ground: g });
    }
    let n_wrong = (spec.wrong_fraction * landmarks.len() as f64).round() as usize;
    let mut wrong = Vec::new();
    for i in rng.sample(landmarks.len(), n_wrong) {
        // A mismatched pair: the map position of another place in view, at least 3 m away.
        for _ in 0..1000 {
            let q = random_pixel(&mut rng, spec.image);
            if let Some(g) = seen(&truth, q) {
                if g.distance(landmarks[i].ground) >= 3.0 {
                    landmarks[i].ground = g;
                    wrong.push(landmarks[i].name.clone());
                    break;
                }
            }
        }
    }
    wrong.sort();
    let mut test_points = Vec::new();
    let steps = 40;
    for i in 0..=steps {
        for j in 0..=steps {
            let p = ImagePoint::new(
                spec.image.width as f64 * i as f64 / steps as f64,
                spec.image.height as f64 * j as f64 / steps as f64,
            );
            if let Some(g) = seen(&truth, p) {
                test_points.push((p, g));
            }
        }
    }
    Scene { truth, landmarks, wrong, test_points }
}

/// A spec drawn from the benchmark's ranges: height 6–15 m, tilt 20–60°, focal 500–1500 px,
/// k1 0 to −0.4, 1280×720 or 1920×1080.
pub fn random_spec(rng: &mut SplitMix64, landmarks: usize, noise_px: f64, wrong_fraction: f64) -> SceneSpec {
    let image = if rng.uniform() < 0.5 {
        ImageSize { width: 1280, height: 720 }
    } else {
        ImageSize { width: 1920, height: 1080 }
    };
    SceneSpec {
        height_m: rng.range(6.0, 15.0),
        tilt_deg: rng.range(20.0, 60.0),
        focal_px: rng.range(500.0, 1500.0),
        k1: rng.range(-0.4, 0.0),
        image,
        landmarks,
        noise_px,
        wrong_fraction,
        seed: rng.next_u64(),
    }
}

/// How well an estimated camera maps a scene's test pixels to the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundScore {
    /// Median ground error, metres.
    pub median_m: f64,
    /// 95th percentile ground error, metres (∞ where a test pixel does not reach the ground).
    pub p95_m: f64,
    /// RMS distance between the true and the estimated projection of the test points, pixels.
    pub truth_rms_px: f64,
}

/// The `q` quantile (0..1) of values, nearest rank.
pub fn quantile(values: &mut [f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(|a, b| a.total_cmp(b));
    let k = ((q * values.len() as f64).ceil() as usize).clamp(1, values.len()) - 1;
    values[k]
}

/// Scores a camera on a scene's test points.
pub fn score(scene: &Scene, est: &Camera) -> GroundScore {
    let mut errs = Vec::with_capacity(scene.test_points.len());
    let mut sq = 0.0;
    for (p, g) in &scene.test_points {
        errs.push(est.pixel_to_ground(*p, 0.0).map(|e| e.distance(*g)).unwrap_or(f64::INFINITY));
        sq += est.project_ground(*g, 0.0).map(|q| (q.u - p.u).powi(2) + (q.v - p.v).powi(2)).unwrap_or(f64::INFINITY);
    }
    let n = scene.test_points.len().max(1) as f64;
    GroundScore {
        median_m: quantile(&mut errs.clone(), 0.5),
        p95_m: quantile(&mut errs, 0.95),
        truth_rms_px: (sq / n).sqrt(),
    }
}

/// Whether the solve rejected exactly the wrong landmarks (false rejections, missed ones).
pub fn rejection_counts(scene: &Scene, cal: &Calibration) -> (usize, usize) {
    let rejected = cal.rejected();
    let false_rej = rejected.iter().filter(|r| !scene.wrong.iter().any(|w| w == *r)).count();
    let missed = scene.wrong.iter().filter(|w| !rejected.contains(&w.as_str())).count();
    (false_rej, missed)
}
