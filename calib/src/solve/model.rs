//! The parameter vector and the camera model's fit: residuals in pixels and on the ground, the
//! first camera from a homography, Levenberg–Marquardt over a model's free parameters.

use super::*;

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

pub(super) fn diff_steps(p: &DVector<f64>) -> DVector<f64> {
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
pub(super) fn residuals(cam: &Camera, lms: &[Landmark], idx: &[usize]) -> Option<DVector<f64>> {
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
pub(super) fn ground_residuals(cam: &Camera, lms: &[Landmark], idx: &[usize]) -> Option<DVector<f64>> {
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
pub(super) fn collinear(points: &[Vector2<f64>]) -> bool {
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
pub(super) fn initial_camera(lms: &[Landmark], idx: &[usize], image: ImageSize) -> Option<DVector<f64>> {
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
pub(super) fn rebase(p: &DVector<f64>, r: &Rotation3<f64>, image: ImageSize) -> DVector<f64> {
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
pub(super) fn split(p: &DVector<f64>) -> (DVector<f64>, Rotation3<f64>) {
    let r = Rotation3::from_scaled_axis(Vector3::new(p[0], p[1], p[2]));
    let mut q = p.clone();
    q[0] = 0.0;
    q[1] = 0.0;
    q[2] = 0.0;
    (q, r)
}

/// The free parameters of the LM stage for `model` and `n` inliers.
pub(super) fn lm_free(model: LensModel, n: usize, k2_from: usize) -> [bool; NPARAM] {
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
pub(super) fn fit(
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
pub(super) fn errors(lms: &[Landmark], image: ImageSize, p: &DVector<f64>) -> Vec<f64> {
    let (q, r) = split(p);
    let cam = camera_of(&q, &r, image);
    lms.iter()
        .map(|l| match cam.project_ground(l.ground, 0.0) {
            Ok(x) => (x.u - l.image.u).hypot(x.v - l.image.v),
            Err(_) => f64::INFINITY,
        })
        .collect()
}

pub(super) fn median(v: &mut [f64]) -> f64 {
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
