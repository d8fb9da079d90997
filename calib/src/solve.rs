//! The calibration solve from landmarks:
//!
//! 1. input checks (count, NaN, duplicates, collinear) — errors name the landmark;
//! 2. RANSAC over normalised-DLT homographies (seeded) → the best few consensus sets;
//! 3. from each: initial K, R, t (principal point at the centre, focal from the homography) →
//!    Levenberg–Marquardt over pose, focal and k1 (k2 from 16 inliers), inliers re-classified
//!    under that model until the set settles; the start with the lowest MSAC cost wins, and the
//!    landmarks it leaves out are reported as rejected;
//! 4. a clarabel refinement: trust-region Gauss–Newton whose every step is a QP inside physical
//!    bounds (focal, principal point, distortion) with the lens kept monotonic out to the image
//!    corners (linear inequalities in k1, k2, k3); its parameter set (LM's, all with priors, all
//!    bounded) is chosen by leave-one-out ground error (BENCHMARKS.md, "Calibration");
//! 5. the residual report, the parameters' covariance (for the expected-error heat map) and, on
//!    request, the leave-one-out ground error.

use crate::camera::{Camera, CameraError};
use crate::homography::{dlt, focal_from_homography, pose_from_homography, transfer};
use crate::lm::{jacobian, minimise, LmOptions};
use crate::qp::{constrained_least_squares, QpError};
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector2, Vector3};
use vibe_shared::formats::camera::{CalibrationReport, Distortion, ImageSize, Intrinsics, LandmarkResidual};
use vibe_shared::formats::landmarks::Landmark;
use vibe_shared::rng::SplitMix64;
use vibe_shared::{GroundPoint, ImagePoint};

/// Number of camera parameters: rotation (3), centre (3), f, aspect, cx, cy, k1, k2, p1, p2, k3.
pub const NPARAM: usize = 15;
/// Index of the focal length fx in the parameter vector.
pub const F: usize = 6;
/// Index of the aspect fy / fx.
pub const ASPECT: usize = 7;
/// Index of cx.
pub const CX: usize = 8;
/// Index of cy.
pub const CY: usize = 9;
/// Index of k1.
pub const K1: usize = 10;
/// Index of k2.
pub const K2: usize = 11;
/// Index of p1.
pub const P1: usize = 12;
/// Index of p2.
pub const P2: usize = 13;
/// Index of k3.
pub const K3: usize = 14;

/// Fewest inliers for which the refinement may free all parameters (24 residuals for 14).
pub const MIN_FULL_MODEL: usize = 12;

/// A lens model that is no refinement of the plane ([`Candidate::may_replace_plane`]) may still
/// replace it where the plane's leave-one-out RMS is at least this many times its own: a lens so
/// strong that the homography misses the landmarks themselves (synthetic wide-angle cameras with
/// the principal point at the centre, where the homography's p95 is metres). Below
/// [`MIN_FULL_MODEL`] inliers (where the left-out errors are noisy) the plane must also fail to
/// fit the landmarks within the pixel noise.
pub const CLEAR_LENS: f64 = 2.0;

/// The least pixel noise (1σ per axis) assumed of a landmark's image position when the plane's
/// fit is tested against it ([`CLEAR_LENS`] below [`MIN_FULL_MODEL`] inliers): a point clicked
/// or read from a box is not placed better than a pixel, whatever a fit of a few landmarks says.
pub const CLICK_SIGMA_PX: f64 = 1.0;

/// Fewest inliers from which the model choice may leave the plane: every leave-one-out fit then
/// has at least 7 landmarks (14 residuals for the plane's 8 degrees of freedom); with fewer the
/// left-out errors say more about the fit's exactness than about the model.
pub const MIN_CHOICE: usize = 8;

/// Fewest landmarks the solve accepts (a homography needs four).
pub const MIN_LANDMARKS: usize = 4;

/// Why a calibration could not be solved; names the landmark where one is to blame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// Too few landmarks for the model.
    #[error("{got} landmarks given, the solve needs at least {needed}")]
    TooFew {
        /// How many the model needs.
        needed: usize,
        /// How many were given (or left after outlier rejection).
        got: usize,
    },
    /// A landmark has a NaN or infinite coordinate.
    #[error("landmark {name:?}: non-finite coordinate")]
    NonFinite {
        /// The landmark.
        name: String,
    },
    /// Two landmarks are at the same place in the image or on the map.
    #[error("landmarks {name:?} and {other:?} are at the same place {place}")]
    Duplicate {
        /// The later landmark.
        name: String,
        /// The earlier one.
        other: String,
        /// "in the image" or "on the map".
        place: &'static str,
    },
    /// All landmarks lie on one line (in the image or on the map): no homography.
    #[error("landmarks lie on one line {place}: {names}")]
    Collinear {
        /// The landmarks, comma-separated.
        names: String,
        /// "in the image" or "on the map".
        place: &'static str,
    },
    /// A landmark ends up behind the camera in the solution.
    #[error("landmark {name:?} is behind the solved camera (check its image or map position)")]
    BehindCamera {
        /// The landmark.
        name: String,
    },
    /// The map frame is mirrored relative to the image (the camera would be below the ground).
    #[error(
        "the solved camera is below the ground (z = {z:.2} m): the map frame looks mirrored (is y pointing down?)"
    )]
    Mirrored {
        /// Height of the solved camera centre.
        z: f64,
    },
    /// The numerical solve found no answer.
    #[error("no solution: {0}")]
    NoSolution(String),
}

/// Which refinement follows Levenberg–Marquardt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refinement {
    /// None: the LM answer is final.
    None,
    /// Clarabel trust-region Gauss–Newton over all parameters inside physical bounds.
    Clarabel,
}

/// The lens model fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LensModel {
    /// Pinhole (pose and focal from the homography, refined by LM), no distortion: the
    /// homography-only baseline that ignores the lens.
    Pinhole,
    /// Pose, focal and k1 by LM (k2 too from `k2_from` landmarks on).
    Radial,
    /// LM over all 15 parameters, unconstrained (the comparison that shows what bounds buy).
    Full,
    /// The plain image → ground homography as a camera: no distortion, pose, focal, aspect and
    /// principal point free (eight degrees of freedom on the plane, the rest a flat family held by
    /// a negligible prior), fitted to the *ground* error of the landmarks as OpenCV's
    /// `findHomography(image, ground)` fits it. The model a user fits in three lines, and the
    /// reference every other model must beat ([`SolveOptions::select_model`]).
    Plane,
}

/// Settings of [`solve`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOptions {
    /// Seed of the RANSAC sampler.
    pub seed: u64,
    /// Random 4-samples tried (all of them when there are fewer combinations).
    pub ransac_iterations: usize,
    /// Homography consensus threshold as a fraction of the image diagonal (loose: distortion
    /// bends true landmarks away from any homography).
    pub ransac_fraction: f64,
    /// Smallest final inlier threshold, pixels (the threshold is 3.5 robust σ above this).
    pub inlier_px: f64,
    /// Whether to run the robust stage at all (off: every landmark is an inlier).
    pub robust: bool,
    /// The lens model of the LM stage.
    pub model: LensModel,
    /// Free k2 in the LM stage from this many inlier landmarks on.
    pub k2_from: usize,
    /// The refinement after LM.
    pub refinement: Refinement,
    /// Which parameters the refinement frees.
    pub refine_params: RefineParams,
    /// Choose the final model among the plane (the plain homography), the pinhole without
    /// distortion and the lens models by leave-one-out ground error, the plane unless another is
    /// better by its evidence margin ([`choose`]).
    pub select_model: bool,
}

/// The parameters the clarabel refinement frees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RefineParams {
    /// Those of the LM stage (the refinement then only enforces the bounds and the lens shape).
    SameAsLm,
    /// All but the aspect ratio, inside the physical bounds only.
    AllBounded,
    /// All but the aspect ratio, inside the bounds, with Gaussian priors: principal point at the
    /// centre (σ 3 % of the image), k2 (σ 0.05), k3 (σ 0.02), p1 and p2 (σ 0.002) at zero, each
    /// weighted like one pixel of residual.
    AllWithPriors,
    /// The one of the three above with the smallest leave-one-out ground error on the inliers
    /// (model selection by cross-validation: few landmarks or an ideal lens pick the small
    /// model, a real lens with an off-centre principal point the large one).
    ByLeaveOneOut,
}

impl Default for SolveOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            ransac_iterations: 500,
            ransac_fraction: 0.03,
            inlier_px: 4.0,
            robust: true,
            model: LensModel::Radial,
            k2_from: 16,
            refinement: Refinement::Clarabel,
            refine_params: RefineParams::ByLeaveOneOut,
            select_model: true,
        }
    }
}

/// A model the solve may end with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Candidate {
    /// [`LensModel::Plane`]: the plain homography as a camera.
    Plane,
    /// [`LensModel::Pinhole`]: pose and focal, principal point at the centre, no distortion.
    Pinhole,
    /// The LM stage's model (`opts.model`), then the clarabel refinement with these parameters.
    Lens(Option<RefineParams>),
}

impl Candidate {
    /// Whether the candidate may replace the plane (`model` is the LM stage's): only a model
    /// that frees the principal point, i.e. a refinement of the plane with lens terms added.
    /// The pinhole and the lens model with the principal point held at the image centre are
    /// other 7- and 8-parameter families: on PETS09-S2L1 their lower variance won leave-one-out
    /// (even by two standard errors) where their bias away from the landmarks then cost up to
    /// 1.9× the homography's p95 (BENCHMARKS.md, calibration model choice).
    pub fn may_replace_plane(self, model: LensModel) -> bool {
        match self {
            Self::Plane => true,
            Self::Pinhole | Self::Lens(Some(RefineParams::SameAsLm)) => false,
            Self::Lens(Some(_)) => true,
            Self::Lens(None) => model == LensModel::Full,
        }
    }

    /// A short name for reports.
    pub fn name(self) -> String {
        match self {
            Self::Plane => "plane (homography)".into(),
            Self::Pinhole => "pinhole".into(),
            Self::Lens(None) => "lens (LM)".into(),
            Self::Lens(Some(w)) => format!("lens ({w:?})"),
        }
    }
}

/// Where one more landmark would help most ([`Calibration::suggest`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Suggestion {
    /// The grid cell (row-major index).
    pub cell: usize,
    /// The cell's centre in the image, pixels.
    pub image: ImagePoint,
    /// Where the solved camera puts that pixel on the ground, metres.
    pub ground: GroundPoint,
    /// The predicted RMS ground error over the view (1σ, the parameters' part) once this and
    /// the earlier suggestions are added, metres.
    pub rms_after_m: f64,
}

/// One candidate of the model choice: its leave-one-out ground errors against the plane's.
#[derive(Debug, Clone, PartialEq)]
pub struct ChoiceRow {
    /// The candidate.
    pub candidate: Candidate,
    /// RMS of its leave-one-out ground errors, metres (∞ where a left-out landmark did not
    /// reach the ground).
    pub loo_rms_m: f64,
    /// Mean over the landmarks of (its squared leave-one-out error − the plane's), m², and the
    /// standard error of that mean: a candidate may replace the plane only when mean + SE < 0.
    pub vs_plane: (f64, f64),
}

/// The residual of one landmark under the solved camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Residual {
    /// The landmark's name.
    pub name: String,
    /// Reprojection error, pixels.
    pub px: f64,
    /// Ground error (image point cast to the ground vs the map position), metres; `None` when the
    /// pixel's ray does not meet the ground.
    pub m: Option<f64>,
    /// Whether the landmark was kept.
    pub inlier: bool,
}

/// A solved calibration: the camera, per-landmark residuals and what the heat map needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The solved camera.
    pub camera: Camera,
    /// One entry per input landmark, in input order.
    pub residuals: Vec<Residual>,
    /// RMS reprojection error over the inliers, pixels.
    pub rms_px: f64,
    /// RMS ground error over the inliers, metres.
    pub rms_ground_m: f64,
    /// Covariance of the 15 parameters (zero rows and columns for parameters held fixed).
    pub covariance: DMatrix<f64>,
    /// The parameter vector of the camera (relative to `reference_rotation`).
    pub params: DVector<f64>,
    /// The rotation the first three parameters perturb.
    pub reference_rotation: Rotation3<f64>,
    /// How it was solved, for the report.
    pub note: String,
    /// The refinement's parameter set, if the clarabel refinement ran.
    pub refined_with: Option<RefineParams>,
    /// The model of the answer.
    pub model: Candidate,
    /// The model choice, candidate by candidate (empty when no choice was made).
    pub choice: Vec<ChoiceRow>,
}

impl Calibration {
    /// Names of the landmarks the robust stage rejected.
    pub fn rejected(&self) -> Vec<&str> {
        self.residuals.iter().filter(|r| !r.inlier).map(|r| r.name.as_str()).collect()
    }

    /// The camera file's residual report.
    pub fn report(&self) -> CalibrationReport {
        CalibrationReport {
            rms_px: self.rms_px,
            rms_ground_m: Some(self.rms_ground_m),
            note: Some(self.note.clone()),
            landmarks: self
                .residuals
                .iter()
                .map(|r| LandmarkResidual {
                    name: r.name.clone(),
                    residual_px: r.px,
                    residual_m: r.m,
                    inlier: r.inlier,
                })
                .collect(),
        }
    }

    /// The pixel noise the covariance was computed with: the inliers' reprojection residual,
    /// corrected for the degrees of freedom, at least 0.5 px (pixels, 1σ per axis).
    pub fn sigma_px(&self) -> f64 {
        let inl: Vec<f64> = self.residuals.iter().filter(|r| r.inlier).map(|r| r.px).collect();
        let free = (0..NPARAM).filter(|&i| self.covariance[(i, i)] != 0.0).count();
        let dof = (2 * inl.len()).saturating_sub(free).max(1) as f64;
        (inl.iter().map(|e| e * e).sum::<f64>() / dof).max(0.25).sqrt()
    }

    /// The predicted `q`-quantile of the ground error over `points` (metres): each point's error
    /// taken as an isotropic 2-D Gaussian with its [`expected_ground_error`](Self::expected_ground_error)
    /// at `pixel_sigma`, the quantile of their mixture. Points out of view are left out; `None`
    /// when none is in view.
    pub fn predicted_quantile(&self, points: &[GroundPoint], pixel_sigma: f64, q: f64) -> Option<f64> {
        // per-axis σ of each point: the 1σ radius is √(σx² + σy²) = √2 σ
        let s: Vec<f64> = points
            .iter()
            .filter_map(|&g| self.expected_ground_error(g, pixel_sigma))
            .map(|e| e / std::f64::consts::SQRT_2)
            .filter(|s| *s > 0.0)
            .collect();
        if s.is_empty() {
            return None;
        }
        // P(r > x) = exp(−x² / 2σ²) for a Rayleigh radius; bisection on the mixture's tail
        let tail = |x: f64| s.iter().map(|&si| (-(x * x) / (2.0 * si * si)).exp()).sum::<f64>() / s.len() as f64;
        let (mut lo, mut hi) = (0.0, 10.0 * s.iter().fold(0.0f64, |a, &b| a.max(b)));
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if tail(mid) > 1.0 - q {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some(0.5 * (lo + hi))
    }

    /// Expected ground error (metres, 1σ radius) at a ground point, from the parameters'
    /// covariance and `pixel_sigma` of a point measured in the image; `None` out of view.
    pub fn expected_ground_error(&self, g: GroundPoint, pixel_sigma: f64) -> Option<f64> {
        let (ai, b) = self.ground_sensitivity(g)?;
        let m = &ai * &b;
        let cov = &m * &self.covariance * m.transpose() + &ai * ai.transpose() * pixel_sigma.powi(2);
        let tr = cov[(0, 0)] + cov[(1, 1)];
        (tr.is_finite() && tr >= 0.0).then(|| tr.sqrt())
    }

    /// At ground point `g`: the inverse of ∂pixel/∂ground (2×2) and ∂pixel/∂θ (2×15, zero for
    /// parameters held fixed); `None` out of view.
    fn ground_sensitivity(&self, g: GroundPoint) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
        let world = Vector3::new(g.x, g.y, 0.0);
        let cam = |p: &DVector<f64>| camera_of(p, &self.reference_rotation, self.camera.image);
        let proj = |p: &DVector<f64>, w: &Vector3<f64>| cam(p).project(w).ok().map(|q| Vector2::new(q.u, q.v));
        let h = 1e-4;
        let mut a = nalgebra::Matrix2::zeros();
        for k in 0..2 {
            let mut wp = world;
            let mut wm = world;
            wp[k] += h;
            wm[k] -= h;
            let d = (proj(&self.params, &wp)? - proj(&self.params, &wm)?) / (2.0 * h);
            a.set_column(k, &d);
        }
        let ainv = a.try_inverse()?;
        let steps = diff_steps(&self.params);
        let mut b = DMatrix::<f64>::zeros(2, NPARAM);
        let mut pp = self.params.clone();
        for i in 0..NPARAM {
            if self.covariance[(i, i)] == 0.0 {
                continue;
            }
            pp[i] = self.params[i] + steps[i];
            let up = proj(&pp, &world)?;
            pp[i] = self.params[i] - steps[i];
            let um = proj(&pp, &world)?;
            pp[i] = self.params[i];
            b.set_column(i, &((up - um) / (2.0 * steps[i])));
        }
        Some((DMatrix::from_column_slice(2, 2, ainv.as_slice()), b))
    }

    /// The landmark advisor: where in the image `n` more landmarks would most reduce the
    /// predicted ground error over the view. The view is a grid of image points whose ground
    /// point lies within `max_range_m` of the camera's foot (where detections will be); each
    /// candidate is a cell centre of the same grid; greedily, the candidate whose landmark (two
    /// pixel measurements at [`sigma_px`](Self::sigma_px), at the ground point the solved camera
    /// gives it) lowers the mean predicted parameter variance over the view most is taken, its
    /// information added, and the next chosen. Returns the suggestions in order, each with the
    /// predicted RMS ground error over the view (1σ, the parameters' part) after it, and that
    /// RMS before any as the second value.
    pub fn suggest(&self, n: usize, grid: (usize, usize), max_range_m: f64) -> (Vec<Suggestion>, f64) {
        let (w, h) = (f64::from(self.camera.image.width), f64::from(self.camera.image.height));
        let (gx, gy) = (grid.0.max(2), grid.1.max(2));
        let foot = self.camera.centre();
        let free: Vec<usize> = (0..NPARAM).filter(|&i| self.covariance[(i, i)] != 0.0).collect();
        // per cell: its pixel, its ground point, ∂ground/∂θ and ∂pixel/∂θ over the free parameters
        let cells: Vec<(ImagePoint, GroundPoint, DMatrix<f64>, DMatrix<f64>)> = (0..gx * gy)
            .filter_map(|k| {
                let u = ((k % gx) as f64 + 0.5) * w / gx as f64;
                let v = ((k / gx) as f64 + 0.5) * h / gy as f64;
                let p = ImagePoint::new(u, v);
                let g = self.camera.pixel_to_ground(p, 0.0).ok()?;
                if (g.x - foot.x).hypot(g.y - foot.y) > max_range_m {
                    return None;
                }
                let (ai, b) = self.ground_sensitivity(g)?;
                let b = b.select_columns(&free);
                Some((p, g, &ai * &b, b))
            })
            .collect();
        let cov = DMatrix::from_fn(free.len(), free.len(), |a, b| self.covariance[(free[a], free[b])]);
        let eps = 1e-12 * cov.norm().max(f64::MIN_POSITIVE);
        let Ok(mut info) = cov.clone().pseudo_inverse(eps) else { return (Vec::new(), f64::NAN) };
        let spread = |c: &DMatrix<f64>| -> f64 {
            let t: f64 = cells.iter().map(|(_, _, m, _)| (m * c * m.transpose()).trace()).sum();
            (t / cells.len().max(1) as f64).max(0.0).sqrt()
        };
        let before = spread(&cov);
        let s2 = self.sigma_px().powi(2);
        let mut out: Vec<Suggestion> = Vec::new();
        for _ in 0..n {
            let mut best: Option<(f64, usize, DMatrix<f64>)> = None;
            for (k, (_, _, _, b)) in cells.iter().enumerate() {
                if out.iter().any(|s| s.cell == k) {
                    continue;
                }
                let with = &info + b.transpose() * b / s2;
                let e = 1e-12 * with.norm().max(f64::MIN_POSITIVE);
                let Ok(c) = with.clone().pseudo_inverse(e) else { continue };
                let r = spread(&c);
                if r.is_finite() && best.as_ref().is_none_or(|x| r < x.0) {
                    best = Some((r, k, with));
                }
            }
            let Some((r, k, with)) = best else { break };
            info = with;
            out.push(Suggestion { cell: k, image: cells[k].0, ground: cells[k].1, rms_after_m: r });
        }
        (out, before)
    }
}

/// The camera of a parameter vector.
pub fn camera_of(p: &DVector<f64>, reference: &Rotation3<f64>, image: ImageSize) -> Camera {
    let r = Rotation3::from_scaled_axis(Vector3::new(p[0], p[1], p[2])) * reference;
    Camera::from_centre(
        image,
        Intrinsics { fx: p[F], fy: p[F] * p[ASPECT], cx: p[CX], cy: p[CY] },
        Distortion { k1: p[K1], k2: p[K2], p1: p[P1], p2: p[P2], k3: p[K3] },
        r,
        Vector3::new(p[3], p[4], p[5]),
    )
}

/// The parameter vector of a camera (rotation part zero, relative to the camera's own rotation).
pub fn params_of(c: &Camera) -> DVector<f64> {
    let k = &c.intrinsics;
    let d = &c.distortion;
    let centre = c.centre();
    DVector::from_vec(vec![
        0.0,
        0.0,
        0.0,
        centre.x,
        centre.y,
        centre.z,
        k.fx,
        k.fy / k.fx,
        k.cx,
        k.cy,
        d.k1,
        d.k2,
        d.p1,
        d.p2,
        d.k3,
    ])
}

fn diff_steps(p: &DVector<f64>) -> DVector<f64> {
    let mut s = DVector::from_element(NPARAM, 1e-7);
    for i in 0..3 {
        s[i] = 1e-7;
        s[3 + i] = 1e-6 * (1.0 + p[3 + i].abs());
    }
    s[F] = 1e-6 * p[F].abs().max(1.0);
    s[ASPECT] = 1e-7;
    s[CX] = 1e-4;
    s[CY] = 1e-4;
    s
}

/// Reprojection residuals (u, v per landmark) of `idx`; `None` if any is behind the camera.
fn residuals(cam: &Camera, lms: &[Landmark], idx: &[usize]) -> Option<DVector<f64>> {
    let mut r = DVector::zeros(2 * idx.len());
    for (k, &i) in idx.iter().enumerate() {
        let l = &lms[i];
        let p = cam.project_ground(l.ground, 0.0).ok()?;
        r[2 * k] = p.u - l.image.u;
        r[2 * k + 1] = p.v - l.image.v;
    }
    Some(r)
}

/// Ground residuals (x, y per landmark, metres: image point cast to the ground minus the map
/// position) of `idx`, plus the plane model's negligible prior on aspect and principal point
/// (which pins its flat family without moving the fit); `None` if a pixel misses the ground.
fn ground_residuals(cam: &Camera, lms: &[Landmark], idx: &[usize]) -> Option<DVector<f64>> {
    let mut r = DVector::zeros(2 * idx.len() + 3);
    for (k, &i) in idx.iter().enumerate() {
        let l = &lms[i];
        let g = cam.pixel_to_ground(l.image, 0.0).ok()?;
        r[2 * k] = g.x - l.ground.x;
        r[2 * k + 1] = g.y - l.ground.y;
    }
    let (w, h) = (cam.image.width as f64, cam.image.height as f64);
    let n = 2 * idx.len();
    let k = &cam.intrinsics;
    r[n] = 1e-6 * (k.fy / k.fx - 1.0);
    r[n + 1] = 1e-6 * (k.cx - (0.5 * w - 0.5)) / w;
    r[n + 2] = 1e-6 * (k.cy - (0.5 * h - 0.5)) / h;
    Some(r)
}

/// Checks landmarks for what no solve can use; the error names the landmark.
pub fn check_landmarks(lms: &[Landmark]) -> Result<(), SolveError> {
    for l in lms {
        if ![l.image.u, l.image.v, l.ground.x, l.ground.y].iter().all(|v| v.is_finite()) {
            return Err(SolveError::NonFinite { name: l.name.clone() });
        }
    }
    if lms.len() < MIN_LANDMARKS {
        return Err(SolveError::TooFew { needed: MIN_LANDMARKS, got: lms.len() });
    }
    for (i, a) in lms.iter().enumerate() {
        for b in &lms[..i] {
            if (a.image.u - b.image.u).hypot(a.image.v - b.image.v) < 1e-6 {
                return Err(SolveError::Duplicate {
                    name: a.name.clone(),
                    other: b.name.clone(),
                    place: "in the image",
                });
            }
            if a.ground.distance(b.ground) < 1e-6 {
                return Err(SolveError::Duplicate { name: a.name.clone(), other: b.name.clone(), place: "on the map" });
            }
        }
    }
    let names = || lms.iter().map(|l| l.name.as_str()).collect::<Vec<_>>().join(", ");
    let image: Vec<Vector2<f64>> = lms.iter().map(|l| Vector2::new(l.image.u, l.image.v)).collect();
    let ground: Vec<Vector2<f64>> = lms.iter().map(|l| Vector2::new(l.ground.x, l.ground.y)).collect();
    if collinear(&image) {
        return Err(SolveError::Collinear { names: names(), place: "in the image" });
    }
    if collinear(&ground) {
        return Err(SolveError::Collinear { names: names(), place: "on the map" });
    }
    Ok(())
}

/// Whether points lie (to 0.1 % of their spread) on one line.
fn collinear(points: &[Vector2<f64>]) -> bool {
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let mut s = nalgebra::Matrix2::zeros();
    for p in points {
        let d = p - mean;
        s += d * d.transpose();
    }
    let e = s.symmetric_eigenvalues();
    let (lo, hi) = (e.min(), e.max());
    hi.is_nan() || hi <= 0.0 || lo.max(0.0).sqrt() < 1e-3 * hi.sqrt()
}

/// Initial camera from a subset by DLT: principal point at the image centre, focal from the
/// homography (or, where that is degenerate, the best of a few typical focal lengths), pose from
/// the homography, then LM over pose and focal.
fn initial_camera(lms: &[Landmark], idx: &[usize], image: ImageSize) -> Option<DVector<f64>> {
    let ground: Vec<Vector2<f64>> = idx.iter().map(|&i| Vector2::new(lms[i].ground.x, lms[i].ground.y)).collect();
    let pixels: Vec<Vector2<f64>> = idx.iter().map(|&i| Vector2::new(lms[i].image.u, lms[i].image.v)).collect();
    let h = dlt(&ground, &pixels)?;
    let pp = Vector2::new(0.5 * image.width as f64 - 0.5, 0.5 * image.height as f64 - 0.5);
    let w = image.width.max(image.height) as f64;
    let mut focals: Vec<f64> = vec![0.4 * w, 0.7 * w, 1.0 * w, 1.5 * w, 2.5 * w];
    if let Some(f) = focal_from_homography(&h, pp) {
        if f > 0.05 * w && f < 20.0 * w {
            focals.insert(0, f);
        }
    }
    let mut free = [false; NPARAM];
    free[..6].fill(true);
    free[F] = true;
    let mut best: Option<(f64, DVector<f64>, Rotation3<f64>)> = None;
    for f in focals {
        let k = Matrix3::new(f, 0.0, pp.x, 0.0, f, pp.y, 0.0, 0.0, 1.0);
        let Some((r, t)) = pose_from_homography(&h, &k, ground[0]) else { continue };
        let centre = -(r.inverse() * t);
        let p0 = DVector::from_vec(vec![
            0.0, 0.0, 0.0, centre.x, centre.y, centre.z, f, 1.0, pp.x, pp.y, 0.0, 0.0, 0.0, 0.0, 0.0,
        ]);
        let Some(res) = minimise(
            |p| residuals(&camera_of(p, &r, image), lms, idx),
            &p0,
            &free,
            &diff_steps(&p0),
            &LmOptions::default(),
        ) else {
            continue;
        };
        if best.as_ref().is_none_or(|b| res.cost < b.0) {
            best = Some((res.cost, res.x, r));
        }
    }
    let (_, p, r) = best?;
    Some(rebase(&p, &r, image))
}

/// A parameter vector with the rotation folded into its reference: returns params whose
/// reference rotation is the camera's own; callers keep the camera, not the pair.
fn rebase(p: &DVector<f64>, r: &Rotation3<f64>, image: ImageSize) -> DVector<f64> {
    let cam = camera_of(p, r, image);
    let mut q = params_of(&cam);
    // Store the rotation as a scaled axis relative to the identity is unsafe near π; callers use
    // `split` to recover (params, reference) instead. Here we encode it in the first three slots
    // only transiently.
    let axis = cam.rotation.scaled_axis();
    q[0] = axis.x;
    q[1] = axis.y;
    q[2] = axis.z;
    q
}

/// Splits an absolute parameter vector (rotation as a scaled axis) into a zero-rotation vector
/// and its reference rotation.
fn split(p: &DVector<f64>) -> (DVector<f64>, Rotation3<f64>) {
    let r = Rotation3::from_scaled_axis(Vector3::new(p[0], p[1], p[2]));
    let mut q = p.clone();
    q[0] = 0.0;
    q[1] = 0.0;
    q[2] = 0.0;
    (q, r)
}

/// The free parameters of the LM stage for `model` and `n` inliers.
fn lm_free(model: LensModel, n: usize, k2_from: usize) -> [bool; NPARAM] {
    let mut free = [false; NPARAM];
    free[..6].fill(true);
    free[F] = true;
    match model {
        LensModel::Pinhole => {}
        LensModel::Plane => {
            free[ASPECT] = true;
            free[CX] = true;
            free[CY] = true;
        }
        LensModel::Radial => {
            free[K1] = n >= 5;
            free[K2] = n >= k2_from;
        }
        LensModel::Full => {
            free[ASPECT..].fill(true);
        }
    }
    free
}

/// LM from absolute params `p` over `free` on landmarks `idx`; returns absolute params. The plane
/// model is fitted to the ground error (with no distortion), every other to the reprojection error.
fn fit(
    lms: &[Landmark],
    idx: &[usize],
    image: ImageSize,
    p: &DVector<f64>,
    free: &[bool],
    model: LensModel,
) -> Option<DVector<f64>> {
    let (mut q, r) = split(p);
    let res = if model == LensModel::Plane {
        q.rows_mut(K1, NPARAM - K1).fill(0.0);
        minimise(
            |x| ground_residuals(&camera_of(x, &r, image), lms, idx),
            &q,
            free,
            &diff_steps(&q),
            &LmOptions::default(),
        )?
    } else {
        if model == LensModel::Pinhole {
            q.rows_mut(K1, NPARAM - K1).fill(0.0);
        }
        minimise(|x| residuals(&camera_of(x, &r, image), lms, idx), &q, free, &diff_steps(&q), &LmOptions::default())?
    };
    Some(rebase(&res.x, &r, image))
}

/// Per-landmark reprojection error (pixels) of absolute params; ∞ behind the camera.
fn errors(lms: &[Landmark], image: ImageSize, p: &DVector<f64>) -> Vec<f64> {
    let (q, r) = split(p);
    let cam = camera_of(&q, &r, image);
    lms.iter()
        .map(|l| match cam.project_ground(l.ground, 0.0) {
            Ok(x) => (x.u - l.image.u).hypot(x.v - l.image.v),
            Err(_) => f64::INFINITY,
        })
        .collect()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Consensus sets of RANSAC homographies tried as starts of the LM stage (the best few distinct).
pub const RANSAC_STARTS: usize = 5;

/// The consensus sets (indices) of the best few RANSAC homographies, best first, by `seed`.
fn ransac_homography(lms: &[Landmark], image: ImageSize, opts: &SolveOptions) -> Vec<Vec<usize>> {
    let n = lms.len();
    let ground: Vec<Vector2<f64>> = lms.iter().map(|l| Vector2::new(l.ground.x, l.ground.y)).collect();
    let pixels: Vec<Vector2<f64>> = lms.iter().map(|l| Vector2::new(l.image.u, l.image.v)).collect();
    let diag = (image.width as f64).hypot(image.height as f64);
    let thr = opts.ransac_fraction * diag;
    let mut rng = SplitMix64::new(opts.seed);
    let mut found: Vec<(usize, f64, Vec<usize>)> = Vec::new();
    for _ in 0..opts.ransac_iterations {
        let s = rng.sample(n, 4);
        let g: Vec<_> = s.iter().map(|&i| ground[i]).collect();
        let q: Vec<_> = s.iter().map(|&i| pixels[i]).collect();
        if collinear(&g[..3]) || collinear(&g[1..]) || collinear(&[g[0], g[1], g[3]]) || collinear(&[g[0], g[2], g[3]])
        {
            continue;
        }
        let Some(h) = dlt(&g, &q) else { continue };
        let mut inl = Vec::new();
        let mut sum = 0.0;
        for i in 0..n {
            if let Some(p) = transfer(&h, &ground[i]) {
                let e = (p - pixels[i]).norm();
                if e < thr {
                    inl.push(i);
                    sum += e;
                }
            }
        }
        if inl.len() >= MIN_LANDMARKS && !found.iter().any(|f| f.2 == inl) {
            found.push((inl.len(), sum, inl));
        }
    }
    found.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.total_cmp(&b.1)));
    let mut sets: Vec<Vec<usize>> = found.into_iter().take(RANSAC_STARTS).map(|f| f.2).collect();
    if sets.is_empty() {
        sets.push((0..n).collect());
    }
    sets
}

/// From a consensus set: the first camera, then LM with the inliers re-classified under the
/// model until the set settles. Returns absolute params and the inliers.
fn robust_fit(
    lms: &[Landmark],
    image: ImageSize,
    start: Vec<usize>,
    opts: &SolveOptions,
) -> Option<(DVector<f64>, Vec<usize>)> {
    let n = lms.len();
    let mut inliers = start;
    let mut p = initial_camera(lms, &inliers, image)?;
    let mut last: Vec<usize> = Vec::new();
    for _round in 0..6 {
        let free = lm_free(opts.model, inliers.len(), opts.k2_from);
        p = fit(lms, &inliers, image, &p, &free, opts.model)?;
        if !opts.robust || inliers == last {
            break;
        }
        last = inliers.clone();
        let e = errors(lms, image, &p);
        let mut inlier_e: Vec<f64> = inliers.iter().map(|&i| e[i]).collect();
        let sigma = median(&mut inlier_e) / 1.177;
        let thr = opts.inlier_px.max(3.5 * sigma);
        let next: Vec<usize> = (0..n).filter(|&i| e[i] < thr).collect();
        if next.len() < MIN_LANDMARKS + 1 {
            break;
        }
        inliers = next;
    }
    Some((p, inliers))
}

/// Solves a camera of `image` size from landmarks.
pub fn solve(lms: &[Landmark], image: ImageSize, opts: &SolveOptions) -> Result<Calibration, SolveError> {
    check_landmarks(lms)?;
    let n = lms.len();
    let all: Vec<usize> = (0..n).collect();
    let no_solution = || SolveError::NoSolution("the homography gives no camera in front of the landmarks".into());

    // 1–2. Consensus sets, each the start of the LM stage; keep the one with the lowest MSAC
    // cost over all landmarks (squared error capped at (3 × inlier_px)²), which neither rewards
    // a loose fit that swallows wrong landmarks nor a tight one that drops true ones.
    let starts = if opts.robust && n > MIN_LANDMARKS { ransac_homography(lms, image, opts) } else { vec![all.clone()] };
    let cap = (3.0 * opts.inlier_px).powi(2);
    let mut best: Option<(usize, f64, DVector<f64>, Vec<usize>)> = None;
    for start in starts {
        let Some((q, inl)) = robust_fit(lms, image, start, opts) else { continue };
        let cost = errors(lms, image, &q).iter().map(|e| (e * e).min(cap)).sum::<f64>();
        if best.as_ref().is_none_or(|b| cost < b.1) {
            best = Some((inl.len(), cost, q, inl));
        }
    }
    let (_, _, mut p, inliers) = best.ok_or_else(no_solution)?;
    if inliers.len() < MIN_LANDMARKS {
        return Err(SolveError::TooFew { needed: MIN_LANDMARKS, got: inliers.len() });
    }
    let free = lm_free(opts.model, inliers.len(), opts.k2_from).to_vec();

    // 3. The clarabel refinement.
    let mut note = format!("normalised DLT + LM ({:?})", opts.model);
    let mut used = None;
    let p_lm = p.clone();
    let lens_model = matches!(opts.model, LensModel::Radial | LensModel::Full);
    // the refinement's candidates: the 14-parameter ones only from MIN_FULL_MODEL inliers on
    // (below that the leave-one-out estimate itself is too noisy to trust; benchmark: 9 inliers)
    let refinements: Vec<RefineParams> = match opts.refine_params {
        RefineParams::ByLeaveOneOut if inliers.len() >= MIN_FULL_MODEL => {
            vec![RefineParams::SameAsLm, RefineParams::AllWithPriors, RefineParams::AllBounded]
        }
        RefineParams::ByLeaveOneOut => vec![RefineParams::SameAsLm],
        c => vec![c],
    };
    let refined: Vec<(RefineParams, Result<DVector<f64>, String>)> =
        if opts.refinement == Refinement::Clarabel && lens_model {
            refinements
                .iter()
                .map(|&w| {
                    (
                        w,
                        refine(lms, &inliers, image, &p_lm, &refine_free(w, &free), &priors(w, image))
                            .map_err(|e| e.to_string()),
                    )
                })
                .collect()
        } else {
            Vec::new()
        };
    let mut lenses: Vec<(Candidate, DVector<f64>)> =
        refined.iter().filter_map(|(w, r)| r.as_ref().ok().map(|q| (Candidate::Lens(Some(*w)), q.clone()))).collect();
    for (w, r) in &refined {
        if let Err(e) = r {
            note.push_str(&format!(" (clarabel refinement {w:?} skipped: {e})"));
        }
    }
    if lenses.is_empty() {
        lenses.push((Candidate::Lens(None), p_lm.clone()));
    }
    let mut model = match opts.model {
        LensModel::Plane => Candidate::Plane,
        LensModel::Pinhole => Candidate::Pinhole,
        LensModel::Radial | LensModel::Full => lenses[0].0,
    };
    let mut choice = Vec::new();
    if opts.select_model && lens_model {
        let (winner, rows) = choose(lms, &inliers, image, lenses, opts);
        if let Some((c, q)) = winner {
            model = c;
            p = q;
        }
        let rows_text: Vec<String> = rows
            .iter()
            .map(|r| {
                format!(
                    "{} {:.3} m (vs plane {:+.4} ± {:.4} m²)",
                    r.candidate.name(),
                    r.loo_rms_m,
                    r.vs_plane.0,
                    r.vs_plane.1
                )
            })
            .collect();
        note.push_str(&format!(
            "; model chosen by leave-one-out ground error: the plain homography unless a model beats it by more than one standard error (one that frees the principal point, from {MIN_CHOICE} inliers; a lens model only at {CLEAR_LENS}× lower RMS and, below {MIN_FULL_MODEL} inliers, where the homography misfits the landmarks beyond {CLICK_SIGMA_PX} px noise), then the lowest RMS: {} → {}",
            rows_text.join(", "),
            model.name()
        ));
        choice = rows;
    } else if lens_model && lenses.len() > 1 {
        // no model choice: the refinement with the lowest leave-one-out RMS
        let mut tried = Vec::new();
        let mut best: Option<(f64, usize)> = None;
        for (k, (c, q)) in lenses.iter().enumerate() {
            let e = loo(lms, &inliers, image, q, opts, *c);
            let rms =
                (e.iter().map(|v| v.unwrap_or(f64::INFINITY).powi(2)).sum::<f64>() / e.len().max(1) as f64).sqrt();
            tried.push(format!("{} {rms:.3} m", c.name()));
            if best.is_none_or(|b| rms < b.0) {
                best = Some((rms, k));
            }
        }
        let k = best.map_or(0, |b| b.1);
        note.push_str(&format!(" + clarabel refinement chosen by leave-one-out RMS ({})", tried.join(", ")));
        (model, p) = lenses[k].clone();
    } else if lens_model {
        (model, p) = lenses[0].clone();
    }
    if let Candidate::Lens(Some(w)) = model {
        used = Some(w);
        note.push_str(&format!(" + clarabel bounded trust-region refinement ({w:?})"));
    }
    let (cov_free, cov_prior) = covariance_setup(model, inliers.len(), image, &p_lm, opts);
    if opts.robust {
        note.push_str(" + RANSAC / re-classification");
    }
    let mut cal = finish(lms, image, p, inliers, &cov_free, &cov_prior, &note)?;
    cal.refined_with = used;
    cal.model = model;
    cal.choice = choice;
    Ok(cal)
}

/// The free parameters and the priors (parameter, σ) of candidate `c`'s covariance on `n`
/// inliers; `p_lm` is the LM stage's answer (the refinement's bounds are around it). The
/// parameters the refinement frees beyond LM's carry their prior, or their bounds as a uniform
/// prior (σ = width / √12).
fn covariance_setup(
    c: Candidate,
    n: usize,
    image: ImageSize,
    p_lm: &DVector<f64>,
    opts: &SolveOptions,
) -> (Vec<bool>, Vec<(usize, f64)>) {
    let model = match c {
        Candidate::Plane => LensModel::Plane,
        Candidate::Pinhole => LensModel::Pinhole,
        Candidate::Lens(_) => opts.model,
    };
    let free = lm_free(model, n, opts.k2_from);
    let Candidate::Lens(Some(which)) = c else { return (free.to_vec(), Vec::new()) };
    let rf = refine_free(which, &free);
    let (lo, hi) = bounds(image, p_lm);
    let pri = priors(which, image);
    let prior = (0..NPARAM)
        .filter(|&i| rf[i] && !free[i])
        .map(|i| {
            let from_bounds = (hi[i] - lo[i]) / 12f64.sqrt();
            let from_prior = pri.iter().find(|x| x.0 == i).map_or(f64::INFINITY, |x| x.2);
            (i, from_bounds.min(from_prior))
        })
        .collect();
    (rf.to_vec(), prior)
}

/// The model choice on the inliers: the plane (the plain homography as a camera), the pinhole
/// and the lens models (`lenses`: the refinements tried, with their absolute params), each fitted
/// and scored by its leave-one-out ground errors. The plane is the default; another candidate
/// replaces it only when its mean squared leave-one-out error is below the plane's by more than
/// one standard error of the paired difference (the one-standard-error rule of cross-validated
/// model choice: the estimate from a dozen landmarks is noisy), only if it may
/// ([`Candidate::may_replace_plane`]) and only from [`MIN_CHOICE`] inliers; among those that
/// qualify the lowest wins. Returns the winner (`None`: no plane fit) and the table.
fn choose(
    lms: &[Landmark],
    idx: &[usize],
    image: ImageSize,
    lenses: Vec<(Candidate, DVector<f64>)>,
    opts: &SolveOptions,
) -> (Option<(Candidate, DVector<f64>)>, Vec<ChoiceRow>) {
    let Some(start) = lenses.first().map(|l| l.1.clone()) else { return (None, Vec::new()) };
    let pin_free = lm_free(LensModel::Pinhole, idx.len(), opts.k2_from);
    let plane_free = lm_free(LensModel::Plane, idx.len(), opts.k2_from);
    let Some(pinhole) = fit(lms, idx, image, &start, &pin_free, LensModel::Pinhole) else {
        return (None, Vec::new());
    };
    let Some(plane) = fit(lms, idx, image, &pinhole, &plane_free, LensModel::Plane) else {
        return (None, Vec::new());
    };
    let mut cands = vec![(Candidate::Plane, plane), (Candidate::Pinhole, pinhole)];
    cands.extend(lenses);
    let errs: Vec<Vec<f64>> = cands
        .iter()
        .map(|(c, p)| loo(lms, idx, image, p, opts, *c).iter().map(|e| e.map_or(f64::INFINITY, |v| v * v)).collect())
        .collect();
    let n = idx.len().max(1) as f64;
    let errs_plane = errs[0].iter().sum::<f64>() / n;
    let mut rows = Vec::new();
    let mut best: Option<(f64, usize)> = None;
    for (k, (c, _)) in cands.iter().enumerate() {
        let mse = errs[k].iter().sum::<f64>() / n;
        let d: Vec<f64> = errs[k].iter().zip(&errs[0]).map(|(a, b)| a - b).collect();
        let d_mean = d.iter().sum::<f64>() / n;
        let var = d.iter().map(|v| (v - d_mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
        let se = (var / n).sqrt();
        rows.push(ChoiceRow { candidate: *c, loo_rms_m: mse.sqrt(), vs_plane: (d_mean, se) });
        // and per landmark the log of the ratio of the two errors: scale-free, where squared
        // ground errors are heavy-tailed (one far landmark's metres decide their mean and its
        // standard error, so that test alone cannot see a homography metres off)
        let r: Vec<f64> = errs[k].iter().zip(&errs[0]).map(|(a, b)| 0.5 * (a.max(1e-12) / b.max(1e-12)).ln()).collect();
        let r_mean = r.iter().sum::<f64>() / n;
        let r_se = (r.iter().map(|v| (v - r_mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0) / n).sqrt();
        let beats = |m: f64, se: f64| m.is_finite() && se.is_finite() && m + se < 0.0;
        let eligible = k == 0
            || (((idx.len() >= MIN_CHOICE && c.may_replace_plane(opts.model))
                || (matches!(c, Candidate::Lens(_))
                    && mse * CLEAR_LENS.powi(2) <= errs_plane
                    && (idx.len() >= MIN_FULL_MODEL
                        || plane_misfits(lms, idx, image, &cands[0].1, &cands[k].1, opts))))
                && (beats(d_mean, se) || beats(r_mean, r_se)));
        if eligible && mse.is_finite() && best.is_none_or(|b| mse < b.0) {
            best = Some((mse, k));
        }
    }
    let k = best.map_or(0, |b| b.1);
    (Some(cands[k].clone()), rows)
}

/// Whether the plane (params `plane`) fails to fit the landmarks `idx` themselves: its
/// reprojection residuals are beyond the pixel noise at the 1 % level (χ² with 2n − 8 degrees of
/// freedom), the noise taken from the lens fit `lens` (corrected for its free parameters) and at
/// least [`CLICK_SIGMA_PX`]. With fewer than [`MIN_FULL_MODEL`] landmarks the left-out errors
/// alone cannot tell a lens from a lens model fitted to the noise (a lens fit of 8 landmarks
/// with 8 parameters is exact to a fraction of a pixel); a lens the homography cannot follow
/// shows in the landmarks themselves.
fn plane_misfits(
    lms: &[Landmark],
    idx: &[usize],
    image: ImageSize,
    plane: &DVector<f64>,
    lens: &DVector<f64>,
    opts: &SolveOptions,
) -> bool {
    let rss = |p: &DVector<f64>| {
        let e = errors(lms, image, p);
        idx.iter().map(|&i| e[i] * e[i]).sum::<f64>()
    };
    let n2 = 2 * idx.len();
    let lens_free = lm_free(opts.model, idx.len(), opts.k2_from).iter().filter(|f| **f).count();
    let var = (rss(lens) / n2.saturating_sub(lens_free).max(1) as f64).max(CLICK_SIGMA_PX.powi(2));
    let dof = n2.saturating_sub(8).max(1) as f64;
    // the 99 % quantile of χ²(dof), Wilson–Hilferty
    let a = 2.0 / (9.0 * dof);
    let q99 = dof * (1.0 - a + 2.326 * a.sqrt()).powi(3);
    let stat = rss(plane) / var;
    stat.is_finite() && stat > q99
}

/// The fit of candidate `c` on the landmarks `idx` from absolute params `start`: for the lens
/// model LM (the model's parameters) then, where asked, the clarabel refinement.
fn stage(
    lms: &[Landmark],
    idx: &[usize],
    image: ImageSize,
    start: &DVector<f64>,
    opts: &SolveOptions,
    c: Candidate,
) -> Option<DVector<f64>> {
    let model = match c {
        Candidate::Plane => LensModel::Plane,
        Candidate::Pinhole => LensModel::Pinhole,
        Candidate::Lens(_) => opts.model,
    };
    let free = lm_free(model, idx.len(), opts.k2_from);
    let p = fit(lms, idx, image, start, &free, model)?;
    match c {
        // where the refinement fails the LM answer stands, as in the solve itself
        Candidate::Lens(Some(w)) => {
            refine(lms, idx, image, &p, &refine_free(w, &free), &priors(w, image)).ok().or(Some(p))
        }
        _ => Some(p),
    }
}

/// Ground error of each landmark of `idx` when candidate `c` is fitted without it, from `start`
/// (`None`: its pixel did not reach the ground, or the fit failed).
fn loo(
    lms: &[Landmark],
    idx: &[usize],
    image: ImageSize,
    start: &DVector<f64>,
    opts: &SolveOptions,
    c: Candidate,
) -> Vec<Option<f64>> {
    idx.iter()
        .map(|&out| {
            let rest: Vec<usize> = idx.iter().copied().filter(|&i| i != out).collect();
            let p = stage(lms, &rest, image, start, opts, c)?;
            let (q, r) = split(&p);
            let l = &lms[out];
            camera_of(&q, &r, image).pixel_to_ground(l.image, 0.0).ok().map(|g| g.distance(l.ground))
        })
        .collect()
}

/// Parameters the refinement frees: all but the aspect ratio (square pixels are the physical
/// prior for traffic cameras; a free aspect trades against the focal on a plane).
fn refine_free(which: RefineParams, lm: &[bool]) -> [bool; NPARAM] {
    let mut f = [true; NPARAM];
    if which == RefineParams::SameAsLm {
        f.copy_from_slice(lm);
    }
    f[ASPECT] = false;
    f
}

/// The priors (parameter, mean, σ) of a refinement.
fn priors(which: RefineParams, image: ImageSize) -> Vec<(usize, f64, f64)> {
    if which != RefineParams::AllWithPriors {
        return Vec::new();
    }
    let (w, h) = (image.width as f64, image.height as f64);
    vec![
        (CX, 0.5 * w - 0.5, 0.03 * w),
        (CY, 0.5 * h - 0.5, 0.03 * h),
        (K2, 0.0, 0.05),
        (K3, 0.0, 0.02),
        (P1, 0.0, 0.002),
        (P2, 0.0, 0.002),
    ]
}

/// Physical bounds on the intrinsics (absolute): focal within a factor 2 of the LM answer,
/// principal point within 5 % of the image of its centre, distortion within typical lens ranges.
fn bounds(image: ImageSize, p: &DVector<f64>) -> (DVector<f64>, DVector<f64>) {
    let (w, h) = (image.width as f64, image.height as f64);
    let inf = f64::INFINITY;
    let mut lo = DVector::from_element(NPARAM, -inf);
    let mut hi = DVector::from_element(NPARAM, inf);
    lo[F] = 0.5 * p[F];
    hi[F] = 2.0 * p[F];
    lo[ASPECT] = 1.0;
    hi[ASPECT] = 1.0;
    lo[CX] = 0.45 * w;
    hi[CX] = 0.55 * w;
    lo[CY] = 0.45 * h;
    hi[CY] = 0.55 * h;
    for (i, b) in [(K1, 1.0), (K2, 0.5), (P1, 0.01), (P2, 0.01), (K3, 0.5)] {
        lo[i] = -b;
        hi[i] = b;
    }
    (lo, hi)
}

/// Trust-region Gauss–Newton inside the physical bounds, each step a clarabel QP: minimise the
/// linearised reprojection error subject to the bounds, a box trust region around the current
/// point, and a lens that stays monotonic (d r_d / d r ≥ 0.1) out to the image corners.
fn refine(
    lms: &[Landmark],
    idx: &[usize],
    image: ImageSize,
    p_abs: &DVector<f64>,
    free: &[bool; NPARAM],
    priors: &[(usize, f64, f64)],
) -> Result<DVector<f64>, QpError> {
    let (mut x, r) = split(p_abs);
    let free = *free;
    let priors: Vec<(usize, f64, f64)> = priors.iter().copied().filter(|p| free[p.0]).collect();
    let steps = diff_steps(&x);
    let prior_cost = |x: &DVector<f64>| priors.iter().map(|&(i, m, s)| ((x[i] - m) / s).powi(2)).sum::<f64>();
    let cost =
        |x: &DVector<f64>| residuals(&camera_of(x, &r, image), lms, idx).map(|v| v.norm_squared() + prior_cost(x));
    let mut c0 = cost(&x).ok_or(QpError::NonFinite("start"))?;
    // Trust-region radius per parameter (absolute units).
    let mut radius = DVector::from_element(NPARAM, 0.0);
    for i in 0..3 {
        radius[i] = 0.01;
        radius[3 + i] = 0.5;
    }
    radius[F] = 0.05 * x[F];
    radius[CX] = 0.02 * image.width as f64;
    radius[CY] = 0.02 * image.height as f64;
    for i in [K1, K2, K3] {
        radius[i] = 0.05;
    }
    radius[P1] = 0.002;
    radius[P2] = 0.002;
    // The focal bounds are relative to the start: a start that is not a real camera (LM can end
    // at a negative or non-finite focal on degenerate input) has no physical box to refine in.
    if !(x[F].is_finite() && x[F] > 0.0) {
        return Err(QpError::Setup(format!("focal length {} is not positive", x[F])));
    }
    let (blo, bhi) = bounds(image, &x);
    // Clamp the start into the box (LM may have left it, e.g. a focal from a Full model).
    for i in 0..NPARAM {
        if free[i] {
            x[i] = x[i].max(blo[i]).min(bhi[i]);
        }
    }
    if let Some(c) = cost(&x) {
        c0 = c;
    }
    let corner_r = {
        let cam = camera_of(&x, &r, image);
        let corners = [
            (0.0, 0.0),
            (image.width as f64, 0.0),
            (0.0, image.height as f64),
            (image.width as f64, image.height as f64),
        ];
        corners
            .iter()
            .map(|&(u, v)| {
                ((u - cam.intrinsics.cx) / cam.intrinsics.fx).hypot((v - cam.intrinsics.cy) / cam.intrinsics.fy)
            })
            .fold(0.0, f64::max)
            * 1.2
    };
    let idxf: Vec<usize> = (0..NPARAM).filter(|&i| free[i]).collect();
    for _ in 0..30 {
        let mut f = |y: &DVector<f64>| residuals(&camera_of(y, &r, image), lms, idx);
        let Some(res) = f(&x) else { break };
        let Some(j) = jacobian(&mut f, &x, &free, &steps) else { break };
        let mut a = j.select_columns(&idxf);
        let mut b = -res;
        if !priors.is_empty() {
            let n0 = a.nrows();
            a = a.resize_vertically(n0 + priors.len(), 0.0);
            b = b.resize_vertically(n0 + priors.len(), 0.0);
            for (row, &(i, m, s)) in priors.iter().enumerate() {
                let k = idxf.iter().position(|&q| q == i).unwrap_or(0);
                a[(n0 + row, k)] = 1.0 / s;
                b[n0 + row] = -(x[i] - m) / s;
            }
        }
        let mut lo = DVector::zeros(idxf.len());
        let mut hi = DVector::zeros(idxf.len());
        for (k, &i) in idxf.iter().enumerate() {
            lo[k] = (-radius[i]).max(blo[i] - x[i]);
            hi[k] = radius[i].min(bhi[i] - x[i]);
            if lo[k] > hi[k] {
                lo[k] = hi[k];
            }
        }
        // Monotonic lens at radii up to the corner: −(3 r² δk1 + 5 r⁴ δk2 + 7 r⁶ δk3) ≤ slope(x) − 0.1.
        let radii = [0.25, 0.5, 0.75, 1.0].map(|s| s * corner_r);
        let mut g = DMatrix::<f64>::zeros(radii.len(), idxf.len());
        let mut hv = DVector::<f64>::zeros(radii.len());
        for (row, &rr) in radii.iter().enumerate() {
            let r2 = rr * rr;
            let slope = 1.0 + 3.0 * x[K1] * r2 + 5.0 * x[K2] * r2 * r2 + 7.0 * x[K3] * r2 * r2 * r2;
            for (k, &i) in idxf.iter().enumerate() {
                g[(row, k)] = match i {
                    K1 => -3.0 * r2,
                    K2 => -5.0 * r2 * r2,
                    K3 => -7.0 * r2 * r2 * r2,
                    _ => 0.0,
                };
            }
            // Where the start already violates it, ask only not to get worse.
            hv[row] = (slope - 0.1).max(0.0);
        }
        let delta = constrained_least_squares(&a, &b, &lo, &hi, &g, &hv)?;
        let mut xn = x.clone();
        for (k, &i) in idxf.iter().enumerate() {
            xn[i] += delta[k];
        }
        match cost(&xn) {
            Some(cn) if cn < c0 => {
                let gain = (c0 - cn) / c0.max(f64::MIN_POSITIVE);
                x = xn;
                c0 = cn;
                radius *= 2.0;
                if gain < 1e-10 {
                    break;
                }
            }
            _ => {
                radius *= 0.25;
                if radius[K1] < 1e-9 {
                    break;
                }
            }
        }
    }
    Ok(rebase(&x, &r, image))
}

/// Builds the result: checks the camera is physical, computes residuals and the covariance.
fn finish(
    lms: &[Landmark],
    image: ImageSize,
    p_abs: DVector<f64>,
    inliers: Vec<usize>,
    free: &[bool],
    prior_sigma: &[(usize, f64)],
    note: &str,
) -> Result<Calibration, SolveError> {
    let (q, r) = split(&p_abs);
    let camera = camera_of(&q, &r, image);
    if !q.iter().all(|v| v.is_finite()) {
        return Err(SolveError::NoSolution("non-finite parameters".into()));
    }
    if camera.centre().z <= 0.0 {
        return Err(SolveError::Mirrored { z: camera.centre().z });
    }
    let mut out = Vec::with_capacity(lms.len());
    let (mut sp, mut sm, mut nm) = (0.0, 0.0, 0usize);
    for (i, l) in lms.iter().enumerate() {
        let inlier = inliers.contains(&i);
        let px = match camera.project_ground(l.ground, 0.0) {
            Ok(x) => (x.u - l.image.u).hypot(x.v - l.image.v),
            Err(CameraError::BehindCamera { .. }) => return Err(SolveError::BehindCamera { name: l.name.clone() }),
            Err(_) => f64::INFINITY,
        };
        let m = camera.pixel_to_ground(l.image, 0.0).ok().map(|g| g.distance(l.ground));
        if inlier {
            sp += px * px;
            if let Some(m) = m {
                sm += m * m;
                nm += 1;
            }
        }
        out.push(Residual { name: l.name.clone(), px, m, inlier });
    }
    let ni = inliers.len().max(1) as f64;
    let rms_px = (sp / ni).sqrt();
    let rms_ground_m = if nm > 0 { (sm / nm as f64).sqrt() } else { f64::NAN };

    // Covariance σ² (JᵀJ)⁻¹ over the free parameters, σ² from the residuals (dof-corrected,
    // at least 0.5 px so that an exact fit still shows its geometry's weakness).
    let mut f = |y: &DVector<f64>| residuals(&camera_of(y, &r, image), lms, &inliers);
    let mut covariance = DMatrix::zeros(NPARAM, NPARAM);
    let idxf: Vec<usize> = (0..NPARAM).filter(|&i| free[i]).collect();
    if let Some(j) = jacobian(&mut f, &q, free, &diff_steps(&q)) {
        let js = j.select_columns(&idxf);
        let dof = (2 * inliers.len()).saturating_sub(idxf.len()).max(1) as f64;
        let sigma2 = (sp / dof).max(0.25);
        // Information: JᵀJ / σ² plus 1 / s² of each prior.
        let mut info = js.transpose() * &js / sigma2;
        for &(i, sd) in prior_sigma {
            if let Some(a) = idxf.iter().position(|&q| q == i) {
                info[(a, a)] += 1.0 / (sd * sd);
            }
        }
        let eps = 1e-12 * info.norm();
        if let Ok(pinv) = info.pseudo_inverse(eps) {
            for (a, &i) in idxf.iter().enumerate() {
                for (b, &k) in idxf.iter().enumerate() {
                    covariance[(i, k)] = pinv[(a, b)];
                }
            }
        }
    }
    Ok(Calibration {
        camera,
        residuals: out,
        rms_px,
        rms_ground_m,
        covariance,
        params: q,
        reference_rotation: r,
        note: note.to_string(),
        refined_with: None,
        model: Candidate::Lens(None),
        choice: Vec::new(),
    })
}

/// Leave-one-out ground error: for each inlier, solve without it (from the solution, no robust
/// stage) and measure how far its image point lands from its map position (metres).
pub fn leave_one_out(lms: &[Landmark], cal: &Calibration, opts: &SolveOptions) -> Vec<(String, Option<f64>)> {
    let inl: Vec<usize> = (0..lms.len()).filter(|&i| cal.residuals.get(i).is_some_and(|r| r.inlier)).collect();
    let start = rebase(&cal.params, &cal.reference_rotation, cal.camera.image);
    let image = cal.camera.image;
    let errs = loo(lms, &inl, image, &start, opts, cal.model);
    inl.iter().zip(errs).map(|(&i, e)| (lms[i].name.clone(), e)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{scene, score, SceneSpec};
    use vibe_shared::ImagePoint;

    fn spec(seed: u64) -> SceneSpec {
        SceneSpec {
            height_m: 10.0,
            tilt_deg: 35.0,
            focal_px: 1000.0,
            k1: -0.25,
            image: ImageSize { width: 1920, height: 1080 },
            landmarks: 12,
            noise_px: 1.0,
            wrong_fraction: 0.0,
            seed,
        }
    }

    #[test]
    fn exact_landmarks_give_the_true_camera() {
        let s = scene(&SceneSpec { noise_px: 0.0, landmarks: 16, ..spec(3) });
        let cal = solve(&s.landmarks, s.truth.image, &SolveOptions::default()).unwrap();
        let sc = score(&s, &cal.camera);
        assert!(cal.rms_px < 1e-3, "{}", cal.rms_px);
        assert!(sc.p95_m < 0.01, "{sc:?}");
        assert!(cal.rejected().is_empty());
    }

    /// The targets on the benchmark's seeded scenes (10 scenes, drawn from its ranges):
    /// 12 landmarks, 1 px noise: p95 ground error ≤ 0.15 m and reprojection RMS ≤ 1.2 px;
    /// with 25 % wrong landmarks: p95 ≤ 0.3 m.
    #[test]
    fn targets_on_synthetic_cameras() {
        let default = SolveOptions::default();
        let m = crate::bench::Method { name: "default", options: default };
        let conds = crate::bench::conditions();
        let clean = crate::bench::run(&conds[0], &m, 10, 7);
        assert_eq!((conds[0].landmarks, conds[0].noise_px, conds[0].wrong_fraction), (12, 1.0, 0.0));
        assert_eq!(clean.failures, 0);
        assert!(clean.p95_m <= 0.15, "p95 ground error {:.3} m > 0.15 m", clean.p95_m);
        assert!(clean.rms_px <= 1.2, "reprojection RMS {:.3} px > 1.2 px", clean.rms_px);
        let wrong = crate::bench::run(&conds[1], &m, 10, 7);
        assert_eq!(conds[1].wrong_fraction, 0.25);
        assert!(wrong.p95_m <= 0.3, "p95 ground error with 25 % wrong landmarks {:.3} m > 0.3 m", wrong.p95_m);
        assert_eq!(wrong.missed_wrong, 0);
    }

    #[test]
    fn bad_input_names_the_landmark() {
        let s = scene(&spec(5));
        let mut l = s.landmarks.clone();
        l[3].ground.x = f64::NAN;
        assert_eq!(
            solve(&l, s.truth.image, &SolveOptions::default()),
            Err(SolveError::NonFinite { name: "L04".into() })
        );
        assert!(matches!(
            solve(&s.landmarks[..3], s.truth.image, &SolveOptions::default()),
            Err(SolveError::TooFew { got: 3, .. })
        ));
        let mut l = s.landmarks.clone();
        l[5].image = l[2].image;
        assert!(
            matches!(solve(&l, s.truth.image, &SolveOptions::default()), Err(SolveError::Duplicate { ref name, ref other, .. }) if name == "L06" && other == "L03")
        );
        let mut l = s.landmarks.clone();
        l[7].ground = l[1].ground;
        assert!(matches!(
            solve(&l, s.truth.image, &SolveOptions::default()),
            Err(SolveError::Duplicate { place: "on the map", .. })
        ));
        let line: Vec<Landmark> = (0..6)
            .map(|i| Landmark {
                name: format!("P{i}"),
                image: ImagePoint::new(100.0 + 50.0 * i as f64, 300.0 + 7.0 * i as f64),
                ground: GroundPoint::new(i as f64, 2.0 * i as f64),
            })
            .collect();
        assert!(matches!(
            solve(&line, s.truth.image, &SolveOptions::default()),
            Err(SolveError::Collinear { place: "in the image", .. })
        ));
        let mut l = line.clone();
        for (i, x) in l.iter_mut().enumerate() {
            x.image.v += (i * i) as f64 * 13.0;
        }
        assert!(matches!(
            solve(&l, s.truth.image, &SolveOptions::default()),
            Err(SolveError::Collinear { place: "on the map", .. })
        ));
    }

    #[test]
    fn landmark_behind_the_camera_is_named() {
        let s = scene(&spec(8));
        let mut l = s.landmarks.clone();
        // 10 m behind the camera's foot, opposite its viewing direction.
        let c = s.truth.centre();
        let back = s.truth.rotation.inverse() * Vector3::new(0.0, 0.0, 1.0);
        let b = Vector2::new(back.x, back.y).normalize() * -10.0;
        l[4].ground = GroundPoint::new(c.x + b.x, c.y + b.y);
        assert_eq!(
            solve(&l, s.truth.image, &SolveOptions::default()),
            Err(SolveError::BehindCamera { name: "L05".into() })
        );
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        /// Arbitrary landmarks never panic the solve: an answer or an error.
        #[test]
        fn arbitrary_landmarks_never_panic(
            pts in proptest::collection::vec((-1e4f64..1e4, -1e4f64..1e4, -1e3f64..1e3, -1e3f64..1e3), 0..9),
        ) {
            let l: Vec<Landmark> = pts
                .iter()
                .enumerate()
                .map(|(i, &(u, v, x, y))| Landmark { name: format!("P{i}"), image: ImagePoint::new(u, v), ground: GroundPoint::new(x, y) })
                .collect();
            let _ = solve(&l, ImageSize { width: 1280, height: 720 }, &SolveOptions::default());
        }
    }

    #[test]
    fn mirrored_map_is_an_error() {
        let s = scene(&spec(6));
        let l: Vec<Landmark> = s
            .landmarks
            .iter()
            .map(|l| Landmark { ground: GroundPoint::new(l.ground.x, -l.ground.y), ..l.clone() })
            .collect();
        assert!(matches!(solve(&l, s.truth.image, &SolveOptions::default()), Err(SolveError::Mirrored { .. })));
    }

    #[test]
    fn wrong_landmarks_are_named() {
        let s = scene(&SceneSpec { wrong_fraction: 0.25, landmarks: 16, ..spec(11) });
        let cal = solve(&s.landmarks, s.truth.image, &SolveOptions::default()).unwrap();
        let mut rej: Vec<String> = cal.rejected().iter().map(|s| s.to_string()).collect();
        rej.sort();
        assert_eq!(rej, s.wrong);
        assert!(score(&s, &cal.camera).p95_m < 0.3);
        let report = cal.report();
        assert_eq!(report.landmarks.iter().filter(|l| !l.inlier).count(), s.wrong.len());
        let loo = leave_one_out(&s.landmarks, &cal, &SolveOptions::default());
        assert_eq!(loo.len(), 12);
        assert!(loo.iter().all(|(_, e)| e.is_some_and(|e| e < 1.0)), "{loo:?}");
        assert!(cal.expected_ground_error(s.test_points[0].1, 1.0).is_some_and(|e| e > 0.0 && e < 1.0));
    }
}

#[cfg(test)]
mod uncertainty_tests {
    use super::*;
    use crate::synthetic::{random_spec, scene};

    /// The heat map's expected ground error (calibration part, pixel σ 0) is the right size: over
    /// 12 seeded scenes the RMS of the true ground error is within a factor 3 of the RMS
    /// predicted. Measured: ratio 0.49 pooled, 0.36–1.21 per scene (the map is conservative).
    #[test]
    fn expected_ground_error_matches_actual() {
        let mut rng = vibe_shared::rng::SplitMix64::new(99);
        let (mut actual, mut predicted, mut n) = (0.0, 0.0, 0usize);
        let mut per_scene = Vec::new();
        for _ in 0..12 {
            let s = scene(&random_spec(&mut rng, 12, 1.0, 0.0));
            let opts = SolveOptions::default();
            let Ok(cal) = solve(&s.landmarks, s.truth.image, &opts) else { continue };
            let (mut a1, mut p1) = (0.0, 0.0);
            for (p, g) in s.test_points.iter().step_by(7) {
                let (Ok(e), Some(x)) = (cal.camera.pixel_to_ground(*p, 0.0), cal.expected_ground_error(*g, 0.0)) else {
                    continue;
                };
                actual += e.distance(*g).powi(2);
                predicted += x * x;
                a1 += e.distance(*g).powi(2);
                p1 += x * x;
                n += 1;
            }
            per_scene.push((a1 / p1).sqrt());
        }
        let ratio = (actual / predicted).sqrt();
        eprintln!("actual / predicted ground error RMS over {n} points: {ratio:.3}; per scene {per_scene:.2?}");
        assert!(n > 500 && (1.0 / 3.0..=3.0).contains(&ratio), "ratio {ratio:.3} over {n} points");
    }
}
