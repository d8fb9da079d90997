//! The model choice: every candidate (the plane, the pinhole, the lens refinements) fitted and
//! scored by its leave-one-out ground errors against the plain homography.

use super::*;

/// The free parameters and the priors (parameter, σ) of candidate `c`'s covariance on `n`
/// inliers; `p_lm` is the LM stage's answer (the refinement's bounds are around it). The
/// parameters the refinement frees beyond LM's carry their prior, or their bounds as a uniform
/// prior (σ = width / √12).
pub(super) fn covariance_setup(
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
pub(super) fn choose(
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
pub(super) fn plane_misfits(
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
pub(super) fn stage(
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
pub(super) fn loo(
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
