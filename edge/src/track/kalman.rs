//! The constant-velocity Kalman filter every tracker here shares.
//!
//! The state is one (position, velocity) pair per axis, the motion model moves each position by
//! its velocity every frame, and the noise is diagonal. Under those three facts the covariance
//! never couples two axes, so N independent 2×2 filters are exactly the N-axis filter. SORT's
//! 7-state filter is the N = 4 case (centre u, v, area s, aspect r) where the aspect axis starts
//! with zero velocity variance and gets no velocity noise: its velocity then stays 0 for ever.

/// Noise variances of one axis, per frame: process noise on position and on velocity, and the
/// measurement noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisNoise {
    /// Process noise variance added to the position every frame.
    pub position: f64,
    /// Process noise variance added to the velocity every frame.
    pub velocity: f64,
    /// Variance of a measurement of the position.
    pub measurement: f64,
}

impl AxisNoise {
    /// Noise from standard deviations (position, velocity, measurement), scaled by `unit`.
    pub fn from_std(position: f64, velocity: f64, measurement: f64, unit: f64) -> Self {
        Self {
            position: (position * unit).powi(2),
            velocity: (velocity * unit).powi(2),
            measurement: (measurement * unit).powi(2),
        }
    }
}

/// One axis: the estimate and its 2×2 covariance (symmetric, three numbers).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Axis {
    x: f64,
    v: f64,
    pxx: f64,
    pxv: f64,
    pvv: f64,
}

/// A constant-velocity Kalman filter over `N` axes that are measured directly (H = identity on
/// the positions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstantVelocity<const N: usize> {
    axes: [Axis; N],
}

impl<const N: usize> ConstantVelocity<N> {
    /// A filter at the first measurement `z`, velocity 0, with initial variances
    /// `(position, velocity)` per axis.
    pub fn new(z: [f64; N], initial_variance: [(f64, f64); N]) -> Self {
        let mut axes = [Axis { x: 0.0, v: 0.0, pxx: 0.0, pxv: 0.0, pvv: 0.0 }; N];
        for ((axis, x), (pxx, pvv)) in axes.iter_mut().zip(z).zip(initial_variance) {
            *axis = Axis { x, v: 0.0, pxx, pxv: 0.0, pvv };
        }
        Self { axes }
    }

    /// Advance one frame: x ← x + v, P ← F P Fᵀ + Q.
    pub fn predict(&mut self, noise: &[AxisNoise; N]) {
        for (a, q) in self.axes.iter_mut().zip(noise) {
            a.x += a.v;
            a.pxx += 2.0 * a.pxv + a.pvv + q.position;
            a.pxv += a.pvv;
            a.pvv += q.velocity;
        }
    }

    /// Correct with a measurement `z` of the positions.
    pub fn update(&mut self, z: [f64; N], noise: &[AxisNoise; N]) {
        for ((a, z), q) in self.axes.iter_mut().zip(z).zip(noise) {
            let s = a.pxx + q.measurement;
            if s <= 0.0 {
                continue; // no uncertainty anywhere: nothing to correct
            }
            let (kx, kv) = (a.pxx / s, a.pxv / s);
            let innovation = z - a.x;
            a.x += kx * innovation;
            a.v += kv * innovation;
            a.pvv -= kv * a.pxv;
            a.pxx *= 1.0 - kx;
            a.pxv *= 1.0 - kx;
        }
    }

    /// The estimated positions.
    pub fn position(&self) -> [f64; N] {
        self.axes.map(|a| a.x)
    }

    /// The variances of the estimated positions (units²).
    pub fn position_variance(&self) -> [f64; N] {
        self.axes.map(|a| a.pxx)
    }

    /// The estimated velocities (units per frame).
    pub fn velocity(&self) -> [f64; N] {
        self.axes.map(|a| a.v)
    }

    /// The squared Mahalanobis distance of a measurement `z` from the prediction, over the first
    /// `axes` axes (the innovation covariance P + R is diagonal here, so this is exact).
    pub fn mahalanobis_sq(&self, z: &[f64], noise: &[AxisNoise; N]) -> f64 {
        self.axes
            .iter()
            .zip(noise)
            .zip(z)
            .map(|((a, q), z)| {
                let s = a.pxx + q.measurement;
                if s > 0.0 {
                    (z - a.x).powi(2) / s
                } else {
                    f64::INFINITY
                }
            })
            .sum()
    }

    /// Move the estimate by the affine map `p ↦ a·p + t` of the first two axes (camera-motion
    /// compensation): positions by the map, velocities by its linear part, the covariance by its
    /// scale s = √|det a|. That is exact for a similarity (shift, rotation, zoom) when both axes
    /// have the same covariance, which the image-space trackers' isotropic noise gives them;
    /// otherwise the two axes' covariances are averaged first. A filter of fewer than two axes
    /// is left alone.
    pub fn transform(&mut self, a: [[f64; 2]; 2], t: [f64; 2]) {
        if N < 2 {
            return;
        }
        let (p, q) = (self.axes[0], self.axes[1]);
        let s2 = (a[0][0] * a[1][1] - a[0][1] * a[1][0]).abs();
        let cov = |f: fn(&Axis) -> f64| 0.5 * (f(&p) + f(&q)) * s2;
        let (pxx, pxv, pvv) = (cov(|x| x.pxx), cov(|x| x.pxv), cov(|x| x.pvv));
        self.axes[0] =
            Axis { x: a[0][0] * p.x + a[0][1] * q.x + t[0], v: a[0][0] * p.v + a[0][1] * q.v, pxx, pxv, pvv };
        self.axes[1] =
            Axis { x: a[1][0] * p.x + a[1][1] * q.x + t[1], v: a[1][0] * p.v + a[1][1] * q.v, pxx, pxv, pvv };
    }

    /// Set one axis' velocity to zero (SORT does this when the predicted area would go
    /// negative); the covariance is kept. An axis out of range is ignored.
    pub fn stop(&mut self, axis: usize) {
        if let Some(a) = self.axes.get_mut(axis) {
            a.v = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_a_constant_velocity_target() {
        let noise = [AxisNoise { position: 0.01, velocity: 0.001, measurement: 1.0 }; 2];
        let mut kf = ConstantVelocity::new([0.0, 10.0], [(1.0, 100.0); 2]);
        for t in 1..200 {
            kf.predict(&noise);
            kf.update([2.0 * t as f64, 10.0 - 0.5 * t as f64], &noise);
        }
        let [vx, vy] = kf.velocity();
        assert!((vx - 2.0).abs() < 1e-3 && (vy + 0.5).abs() < 1e-3, "{vx} {vy}");
        let [x, _] = kf.position();
        assert!((x - 398.0).abs() < 1e-2, "{x}");
    }

    /// The 2×2 update equals the textbook matrix form (K = P Hᵀ S⁻¹, P ← (I − K H) P).
    #[test]
    fn matches_the_matrix_form() {
        let q = AxisNoise { position: 1.0, velocity: 0.01, measurement: 10.0 };
        let mut kf = ConstantVelocity::new([5.0], [(10.0, 1e4)]);
        kf.predict(&[q]);
        // P after predict by hand: [[10 + 1e4 + 1, 1e4], [1e4, 1e4 + 0.01]]
        let (pxx, pxv, pvv) = (10.0 + 1e4 + 1.0, 1e4, 1e4 + 0.01);
        let s = pxx + 10.0;
        let (kx, kv) = (pxx / s, pxv / s);
        kf.update([7.0], &[q]);
        assert!((kf.position()[0] - (5.0 + kx * 2.0)).abs() < 1e-12);
        assert!((kf.velocity()[0] - kv * 2.0).abs() < 1e-12);
        let a = kf.axes[0];
        assert!((a.pxx - (1.0 - kx) * pxx).abs() < 1e-9);
        assert!((a.pxv - (1.0 - kx) * pxv).abs() < 1e-9);
        assert!((a.pvv - (pvv - kv * pxv)).abs() < 1e-9);
    }

    #[test]
    fn an_axis_without_velocity_variance_keeps_velocity_zero() {
        let q = AxisNoise { position: 1.0, velocity: 0.0, measurement: 10.0 };
        let mut kf = ConstantVelocity::new([1.0], [(10.0, 0.0)]);
        for z in [2.0, 3.0, 4.0, 8.0] {
            kf.predict(&[q]);
            kf.update([z], &[q]);
            assert_eq!(kf.velocity()[0], 0.0);
        }
        assert!(kf.mahalanobis_sq(&[kf.position()[0]], &[q]) == 0.0);
    }
}
