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

mod calibration;
mod choice;
mod model;
mod refine;
mod robust;
#[cfg(test)]
mod tests;

use choice::*;
use model::*;
pub use model::{camera_of, check_landmarks, params_of};
use refine::*;
pub use robust::RANSAC_STARTS;
use robust::*;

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
    /// better by its evidence margin (the model choice, `choice.rs`).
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
