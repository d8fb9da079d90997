//! The robust stage: RANSAC over normalised-DLT homographies, then LM with the inliers
//! re-classified under the model until the set settles.

use super::*;

/// Consensus sets of RANSAC homographies tried as starts of the LM stage (the best few distinct).
pub const RANSAC_STARTS: usize = 5;

/// The consensus sets (indices) of the best few RANSAC homographies, best first, by `seed`.
pub(super) fn ransac_homography(lms: &[Landmark], image: ImageSize, opts: &SolveOptions) -> Vec<Vec<usize>> {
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
pub(super) fn robust_fit(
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
