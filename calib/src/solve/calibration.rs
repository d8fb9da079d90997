//! What a solved calibration can say beyond its camera: the parameters' covariance turned into
//! expected ground errors, their predicted quantiles, and where more landmarks would help.

use super::*;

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
