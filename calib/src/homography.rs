//! The ground-plane homography by the normalised DLT (Hartley's normalisation), and the first
//! estimate of K, R, t from it (principal point at the image centre, square pixels, focal from the
//! two orthonormality constraints on the rotation's first two columns).

use nalgebra::{DMatrix, Matrix3, Rotation3, Vector2, Vector3};

/// A 3×3 homography from ground (x, y, 1) to pixel (u, v, 1), up to scale.
pub type Homography = Matrix3<f64>;

/// Similarity that moves points to their centroid and scales their mean distance to √2.
fn normaliser(points: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let spread = points.iter().map(|p| (p - mean).norm()).sum::<f64>() / n;
    if !(spread.is_finite() && spread > 0.0) {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / spread;
    Some(Matrix3::new(s, 0.0, -s * mean.x, 0.0, s, -s * mean.y, 0.0, 0.0, 1.0))
}

fn apply(m: &Matrix3<f64>, p: &Vector2<f64>) -> Vector2<f64> {
    let q = m * Vector3::new(p.x, p.y, 1.0);
    Vector2::new(q.x / q.z, q.y / q.z)
}

/// Applies a homography to a point; `None` at the line at infinity.
pub fn transfer(h: &Homography, p: &Vector2<f64>) -> Option<Vector2<f64>> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    if q.z.abs() < 1e-300 {
        return None;
    }
    let r = Vector2::new(q.x / q.z, q.y / q.z);
    (r.x.is_finite() && r.y.is_finite()).then_some(r)
}

/// The homography mapping each `from[i]` to `to[i]` (at least 4 pairs, least squares beyond),
/// by the normalised direct linear transform. `None` for degenerate input.
pub fn dlt(from: &[Vector2<f64>], to: &[Vector2<f64>]) -> Option<Homography> {
    if from.len() != to.len() || from.len() < 4 {
        return None;
    }
    let ta = normaliser(from)?;
    let tb = normaliser(to)?;
    let mut a = DMatrix::<f64>::zeros(2 * from.len(), 9);
    for (i, (p, q)) in from.iter().zip(to).enumerate() {
        let p = apply(&ta, p);
        let q = apply(&tb, q);
        let (x, y, u, v) = (p.x, p.y, q.x, q.y);
        let r = 2 * i;
        a.row_mut(r).copy_from_slice(&[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
        a.row_mut(r + 1).copy_from_slice(&[0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
    }
    // The null vector of A: eigenvector of AᵀA with the smallest eigenvalue (works for 4 points,
    // where A is 8×9 and a thin SVD would not return it).
    let ata = a.transpose() * &a;
    let eig = ata.symmetric_eigen();
    let (imin, _) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let h = eig.eigenvectors.column(imin);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let tb_inv = tb.try_inverse()?;
    let hm = tb_inv * hn * ta;
    let scale = hm.norm();
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    let hm = hm / scale;
    hm.iter().all(|v| v.is_finite()).then_some(hm)
}

/// The least-squares homography mapping each `from[i]` to `to[i]` as OpenCV's
/// `findHomography(from, to)` with all points (method 0) fits it: the normalised DLT, then
/// Levenberg–Marquardt on the transfer error measured in the `to` plane. `None` for degenerate
/// input. With `from` pixels and `to` ground points this is the plain image → ground homography,
/// the baseline of the calibration's model choice.
pub fn fit_transfer(from: &[Vector2<f64>], to: &[Vector2<f64>]) -> Option<Homography> {
    use crate::lm::{minimise, LmOptions};
    use nalgebra::DVector;
    let h0 = dlt(from, to)?;
    let x0 = DVector::from_column_slice(h0.as_slice());
    // the overall scale is free: hold the largest entry
    let (fixed, big) = x0.iter().enumerate().max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))?;
    let mut free = [true; 9];
    free[fixed] = false;
    let steps = DVector::from_iterator(9, x0.iter().map(|v| 1e-7 * (v.abs() + 1e-3 * big.abs())));
    let f = |x: &DVector<f64>| {
        let h = Matrix3::from_column_slice(x.as_slice());
        let mut r = DVector::zeros(2 * from.len());
        for (i, (p, q)) in from.iter().zip(to).enumerate() {
            let t = transfer(&h, p)?;
            r[2 * i] = t.x - q.x;
            r[2 * i + 1] = t.y - q.y;
        }
        Some(r)
    };
    let res = minimise(f, &x0, &free, &steps, &LmOptions::default())?;
    let h = Matrix3::from_column_slice(res.x.as_slice());
    let h = h / h.norm();
    h.iter().all(|v| v.is_finite()).then_some(h)
}

/// The focal length (pixels, square pixels) implied by a ground→pixel homography with the
/// principal point at `pp`, from the two constraints r1ᵀr2 = 0 and |r1| = |r2|; `None` when
/// they give no positive answer (e.g. a camera looking straight down).
pub fn focal_from_homography(h: &Homography, pp: Vector2<f64>) -> Option<f64> {
    let t = Matrix3::new(1.0, 0.0, -pp.x, 0.0, 1.0, -pp.y, 0.0, 0.0, 1.0);
    let m = t * h;
    let (h1, h2) = (m.column(0), m.column(1));
    // a w + b = 0 with w = 1/f²
    let eqs = [
        (h1[0] * h2[0] + h1[1] * h2[1], h1[2] * h2[2]),
        (h1[0] * h1[0] + h1[1] * h1[1] - h2[0] * h2[0] - h2[1] * h2[1], h1[2] * h1[2] - h2[2] * h2[2]),
    ];
    let (num, den) = eqs.iter().fold((0.0, 0.0), |(n, d), (a, b)| (n - a * b, d + a * a));
    if den <= 0.0 {
        return None;
    }
    let w = num / den;
    (w.is_finite() && w > 0.0).then(|| 1.0 / w.sqrt())
}

/// The pose (R world→camera, t) from a ground→pixel homography and K, with the ground points in
/// front of the camera (`sample` is one ground point used to pick the sign).
pub fn pose_from_homography(
    h: &Homography,
    k: &Matrix3<f64>,
    sample: Vector2<f64>,
) -> Option<(Rotation3<f64>, Vector3<f64>)> {
    let m = k.try_inverse()? * h;
    let (m1, m2, m3) = (m.column(0).into_owned(), m.column(1).into_owned(), m.column(2).into_owned());
    let norm = 0.5 * (m1.norm() + m2.norm());
    if !(norm.is_finite() && norm > 0.0) {
        return None;
    }
    let mut lambda = 1.0 / norm;
    let depth = (m1 * sample.x + m2 * sample.y + m3).z * lambda;
    if depth < 0.0 {
        lambda = -lambda;
    }
    let r1 = m1 * lambda;
    let r2 = m2 * lambda;
    let r3 = r1.cross(&r2);
    let approx = Matrix3::from_columns(&[r1, r2, r3]);
    // The nearest rotation: U Vᵀ of the SVD (det +1 by construction of r3 for a sane input).
    let svd = approx.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        return None;
    }
    if !r.iter().all(|v| v.is_finite()) {
        return None;
    }
    r = Rotation3::from_matrix(&r).into_inner();
    Some((Rotation3::from_matrix_unchecked(r), m3 * lambda))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::look_rotation;

    #[test]
    fn dlt_recovers_a_known_homography_and_pose() {
        let k = Matrix3::new(1000.0, 0.0, 640.0, 0.0, 1000.0, 360.0, 0.0, 0.0, 1.0);
        let r = look_rotation(0.3, 0.6);
        let centre = Vector3::new(1.0, 2.0, 9.0);
        let t = -(r * centre);
        let h_true =
            k * Matrix3::from_columns(&[r.matrix().column(0).into_owned(), r.matrix().column(1).into_owned(), t]);
        let ground: Vec<Vector2<f64>> = [(10.0, 5.0), (20.0, 8.0), (15.0, 15.0), (8.0, 12.0), (25.0, 2.0)]
            .iter()
            .map(|&(x, y)| Vector2::new(x, y))
            .collect();
        let pix: Vec<Vector2<f64>> = ground.iter().map(|g| transfer(&h_true, g).unwrap()).collect();
        let h = dlt(&ground, &pix).unwrap();
        for (g, p) in ground.iter().zip(&pix) {
            assert!((transfer(&h, g).unwrap() - p).norm() < 1e-8);
        }
        let f = focal_from_homography(&h, Vector2::new(640.0, 360.0)).unwrap();
        assert!((f - 1000.0).abs() < 1e-6, "{f}");
        let (r2, t2) = pose_from_homography(&h, &k, ground[0]).unwrap();
        assert!((r2.matrix() - r.matrix()).abs().max() < 1e-9);
        assert!((t2 - t).norm() < 1e-7);
    }

    #[test]
    fn fit_transfer_is_exact_on_exact_points_and_least_squares_on_noisy_ones() {
        let h_true = Matrix3::new(0.02, 0.001, -5.0, -0.0005, 0.03, -8.0, 0.0001, 0.002, 1.0);
        let pix: Vec<Vector2<f64>> =
            (0..12).map(|i| Vector2::new(50.0 + 53.0 * (i % 4) as f64, 100.0 + 97.0 * (i / 4) as f64)).collect();
        let ground: Vec<Vector2<f64>> = pix.iter().map(|p| transfer(&h_true, p).unwrap()).collect();
        let h = fit_transfer(&pix, &ground).unwrap();
        for (p, g) in pix.iter().zip(&ground) {
            assert!((transfer(&h, p).unwrap() - g).norm() < 1e-9);
        }
        // noisy ground: LM lowers the transfer error below the DLT's (the DLT minimises an
        // algebraic error, not this one)
        let noisy: Vec<Vector2<f64>> = ground
            .iter()
            .enumerate()
            .map(|(i, g)| g + Vector2::new(0.05 * ((i * 7 % 5) as f64 - 2.0), 0.04 * ((i * 3 % 5) as f64 - 2.0)))
            .collect();
        let cost = |h: &Homography| {
            pix.iter().zip(&noisy).map(|(p, g)| (transfer(h, p).unwrap() - g).norm_squared()).sum::<f64>()
        };
        let lm = fit_transfer(&pix, &noisy).unwrap();
        let d = dlt(&pix, &noisy).unwrap();
        assert!(cost(&lm) <= cost(&d) * (1.0 + 1e-12), "{} > {}", cost(&lm), cost(&d));
    }

    #[test]
    fn degenerate_input_is_none() {
        let p = vec![Vector2::new(0.0, 0.0); 4];
        assert!(dlt(&p, &p).is_none());
        assert!(dlt(&p[..3], &p[..3]).is_none());
    }
}
