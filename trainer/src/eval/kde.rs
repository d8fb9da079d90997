//! Kernel-density estimates on fixed grids and the Jensen–Shannon divergence between them.
//!
//! A density is estimated on a regular grid whose axes are fixed in advance ([`Axis`]: range,
//! cell size and Gaussian bandwidth in the axis' unit), never fitted to the file at hand, so that
//! every run, window and data set is compared on the same support. The estimate is the binned
//! KDE: each sample is spread over the centres of its 2^d neighbouring cells by linear (cloud-in-
//! cell) weights, then the histogram is convolved along each axis with a Gaussian of the axis'
//! bandwidth, truncated at [`TRUNCATE`] bandwidths and normalised. Samples beyond an axis' range
//! are clamped to its first or last cell (their mass is kept, at the edge). The result is a
//! probability mass per cell summing to 1 ([`Kde::mass`]); divided by the cell volume it is a
//! density that integrates to 1 over the grid.
//!
//! [`jsd`] is the Jensen–Shannon divergence with base-2 logarithms, so it lies in `[0, 1]`: 0 for
//! identical estimates, 1 for estimates with disjoint supports.

/// Kernels are cut off this many bandwidths from their centre.
pub const TRUNCATE: f64 = 4.0;

/// One axis of a grid: `bins` cells of `step` from `lo`, smoothed with bandwidth `bandwidth`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Axis {
    /// Lower edge of the first cell.
    pub lo: f64,
    /// Cell size.
    pub step: f64,
    /// Number of cells.
    pub bins: usize,
    /// Gaussian kernel standard deviation (same unit as the axis).
    pub bandwidth: f64,
}

impl Axis {
    /// An axis over `[lo, hi]` with cells of `step` (the last cell may reach beyond `hi`).
    pub fn over(lo: f64, hi: f64, step: f64, bandwidth: f64) -> Self {
        let bins = (((hi - lo) / step).ceil() as usize).max(1);
        Self { lo, step, bins, bandwidth }
    }

    /// Upper edge of the last cell.
    pub fn hi(&self) -> f64 {
        self.lo + self.step * self.bins as f64
    }

    /// Centre of cell `i`.
    pub fn centre(&self, i: usize) -> f64 {
        self.lo + (i as f64 + 0.5) * self.step
    }

    /// The truncated Gaussian kernel over whole cells, normalised to sum 1 (offsets `-r..=r`).
    fn kernel(&self) -> Vec<f64> {
        let s = (self.bandwidth / self.step).max(1e-9);
        let r = (TRUNCATE * s).ceil() as i64;
        let k: Vec<f64> = (-r..=r).map(|i| (-0.5 * (i as f64 / s).powi(2)).exp()).collect();
        let sum: f64 = k.iter().sum();
        k.into_iter().map(|v| v / sum).collect()
    }
}

/// A binned kernel-density estimate on a fixed grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Kde {
    /// The axes, outermost first (cell index is row-major over them).
    pub axes: Vec<Axis>,
    /// Probability mass per cell (sums to 1; all zero when there were no samples).
    pub mass: Vec<f64>,
    /// Number of samples estimated from.
    pub samples: usize,
}

impl Kde {
    /// The estimate of `samples` (flat, `axes.len()` values per sample; non-finite samples are
    /// left out).
    pub fn new(axes: &[Axis], samples: &[f64]) -> Self {
        let d = axes.len().max(1);
        let cells: usize = axes.iter().map(|a| a.bins).product();
        let mut h = vec![0.0; cells];
        let mut n = 0usize;
        let mut base = vec![0usize; d];
        let mut frac = vec![0.0f64; d];
        for s in samples.chunks_exact(d) {
            if !s.iter().all(|v| v.is_finite()) {
                continue;
            }
            n += 1;
            for (k, (a, &v)) in axes.iter().zip(s).enumerate() {
                let u = ((v - a.lo) / a.step - 0.5).clamp(0.0, (a.bins - 1) as f64);
                let i = (u.floor() as usize).min(a.bins.saturating_sub(2));
                base[k] = i;
                frac[k] = if a.bins == 1 { 0.0 } else { u - i as f64 };
            }
            // the 2^d corners of the sample's cell
            for corner in 0..(1usize << d) {
                let mut w = 1.0;
                let mut idx = 0usize;
                for (k, a) in axes.iter().enumerate() {
                    let up = (corner >> k) & 1 == 1;
                    let i = base[k] + up as usize;
                    if i >= a.bins {
                        w = 0.0;
                        break;
                    }
                    w *= if up { frac[k] } else { 1.0 - frac[k] };
                    idx = idx * a.bins + i;
                }
                if w > 0.0 {
                    h[idx] += w;
                }
            }
        }
        // separable smoothing, one axis at a time
        let mut stride = cells;
        let mut tmp = vec![0.0; cells];
        for a in axes {
            stride /= a.bins;
            let kernel = a.kernel();
            let r = (kernel.len() / 2) as i64;
            let outer = cells / (a.bins * stride);
            tmp.iter_mut().for_each(|v| *v = 0.0);
            for o in 0..outer {
                for inner in 0..stride {
                    let at = |i: usize| o * a.bins * stride + i * stride + inner;
                    for i in 0..a.bins {
                        let v = h[at(i)];
                        if v == 0.0 {
                            continue;
                        }
                        let lo = (i as i64 - r).max(0) as usize;
                        let hi = ((i as i64 + r) as usize).min(a.bins - 1);
                        for j in lo..=hi {
                            tmp[at(j)] += v * kernel[(j as i64 - i as i64 + r) as usize];
                        }
                    }
                }
            }
            std::mem::swap(&mut h, &mut tmp);
        }
        let total: f64 = h.iter().sum();
        if total > 0.0 {
            h.iter_mut().for_each(|v| *v /= total);
        }
        Self { axes: axes.to_vec(), mass: h, samples: n }
    }

    /// Volume of one cell (product of the steps).
    pub fn cell_volume(&self) -> f64 {
        self.axes.iter().map(|a| a.step).product()
    }
}

/// Jensen–Shannon divergence (log base 2, in `[0, 1]`) between two probability mass vectors of
/// the same grid. Both empty (all zero): 0; one empty: 1.
pub fn jsd(p: &[f64], q: &[f64]) -> f64 {
    assert_eq!(p.len(), q.len(), "JSD of estimates on different grids");
    let (sp, sq): (f64, f64) = (p.iter().sum(), q.iter().sum());
    match (sp > 0.0, sq > 0.0) {
        (false, false) => return 0.0,
        (true, false) | (false, true) => return 1.0,
        _ => {}
    }
    let mut d = 0.0;
    for (&a, &b) in p.iter().zip(q) {
        let (a, b) = (a / sp, b / sq);
        let m = 0.5 * (a + b);
        if a > 0.0 {
            d += 0.5 * a * (a / m).log2();
        }
        if b > 0.0 {
            d += 0.5 * b * (b / m).log2();
        }
    }
    d.clamp(0.0, 1.0)
}

/// JSD between two Bernoulli distributions (rates `p` and `q` of an event).
pub fn jsd_bernoulli(p: f64, q: f64) -> f64 {
    jsd(&[p, 1.0 - p], &[q, 1.0 - q])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jsd_of_itself_is_zero_and_of_a_disjoint_one_is_one() {
        let ax = [Axis::over(0.0, 100.0, 0.5, 1.0)];
        let a: Vec<f64> = (0..200).map(|i| 10.0 + (i % 17) as f64 * 0.3).collect();
        let b: Vec<f64> = (0..150).map(|i| 80.0 + (i % 11) as f64 * 0.2).collect();
        let (ka, kb) = (Kde::new(&ax, &a), Kde::new(&ax, &b));
        assert!(jsd(&ka.mass, &ka.mass).abs() < 1e-12);
        assert!((jsd(&ka.mass, &kb.mass) - 1.0).abs() < 1e-12, "{}", jsd(&ka.mass, &kb.mass));
        // partly overlapping: strictly between, symmetric
        let c: Vec<f64> = a.iter().map(|v| v + 1.5).collect();
        let kc = Kde::new(&ax, &c);
        let (ac, ca) = (jsd(&ka.mass, &kc.mass), jsd(&kc.mass, &ka.mass));
        assert!(ac > 0.01 && ac < 0.99 && (ac - ca).abs() < 1e-12, "{ac} {ca}");
        assert_eq!(jsd(&[0.0, 0.0], &[0.0, 0.0]), 0.0);
        assert_eq!(jsd(&[0.0, 0.0], &[1.0, 0.0]), 1.0);
        assert!(jsd_bernoulli(0.3, 0.3).abs() < 1e-12);
        assert!((jsd_bernoulli(0.0, 1.0) - 1.0).abs() < 1e-12);
        // 2-D: disjoint clusters
        let ax2 = [Axis::over(-50.0, 50.0, 1.0, 1.5), Axis::over(-50.0, 50.0, 1.0, 1.5)];
        let k1 = Kde::new(&ax2, &[-20.0, -20.0, -21.0, -19.0]);
        let k2 = Kde::new(&ax2, &[20.0, 20.0, 22.0, 19.0]);
        assert!((jsd(&k1.mass, &k2.mass) - 1.0).abs() < 1e-12);
        assert!(jsd(&k1.mass, &k1.mass).abs() < 1e-12);
    }

    #[test]
    fn kde_integrates_to_one_and_has_the_kernel_shape() {
        let ax = [Axis::over(0.0, 40.0, 0.1, 0.5)];
        let k = Kde::new(&ax, &[20.0]);
        let density: Vec<f64> = k.mass.iter().map(|m| m / k.cell_volume()).collect();
        let integral: f64 = density.iter().sum::<f64>() * 0.1;
        assert!((integral - 1.0).abs() < 1e-9, "{integral}");
        // peak of a Gaussian of σ = 0.5: 1 / (σ √(2π)) ≈ 0.798
        let peak = density.iter().copied().fold(0.0, f64::max);
        assert!((peak - 0.798).abs() < 0.02, "{peak}");
        // mean and variance: the sample's plus the kernel's σ²
        let xs: Vec<f64> = (0..400).map(|i| 10.0 + (i % 20) as f64).collect();
        let k = Kde::new(&ax, &xs);
        let mean: f64 = k.mass.iter().enumerate().map(|(i, m)| m * ax[0].centre(i)).sum();
        let var: f64 = k.mass.iter().enumerate().map(|(i, m)| m * (ax[0].centre(i) - mean).powi(2)).sum();
        let sm = xs.iter().sum::<f64>() / 400.0;
        let sv = xs.iter().map(|x| (x - sm).powi(2)).sum::<f64>() / 400.0;
        assert!((mean - sm).abs() < 1e-6, "{mean} {sm}");
        assert!((var - sv - 0.25).abs() < 0.01, "{var} {sv}");
        // 3-D integrates to 1 too; out-of-range and non-finite samples are clamped / left out
        let ax3 = [Axis::over(0.0, 10.0, 1.0, 1.0), Axis::over(0.0, 10.0, 1.0, 1.0), Axis::over(0.0, 5.0, 0.5, 0.5)];
        let k3 = Kde::new(&ax3, &[5.0, 5.0, 2.0, 50.0, -3.0, 1.0, f64::NAN, 1.0, 1.0]);
        assert_eq!(k3.samples, 2);
        let total: f64 = k3.mass.iter().sum();
        assert!((total - 1.0).abs() < 1e-9);
        assert!(k3.mass.iter().all(|m| *m >= 0.0));
        assert!(Kde::new(&ax, &[]).mass.iter().all(|m| *m == 0.0));
    }
}
