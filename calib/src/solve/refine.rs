//! The clarabel refinement: trust-region Gauss–Newton whose every step is a QP inside physical
//! bounds, with the lens kept monotonic out to the image corners.

use super::*;

/// Parameters the refinement frees: all but the aspect ratio (square pixels are the physical
/// prior for traffic cameras; a free aspect trades against the focal on a plane).
pub(super) fn refine_free(which: RefineParams, lm: &[bool]) -> [bool; NPARAM] {
    let mut f = [true; NPARAM];
    if which == RefineParams::SameAsLm {
        f.copy_from_slice(lm);
    }
    f[ASPECT] = false;
    f
}

/// The priors (parameter, mean, σ) of a refinement.
pub(super) fn priors(which: RefineParams, image: ImageSize) -> Vec<(usize, f64, f64)> {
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
pub(super) fn bounds(image: ImageSize, p: &DVector<f64>) -> (DVector<f64>, DVector<f64>) {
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
pub(super) fn refine(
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
