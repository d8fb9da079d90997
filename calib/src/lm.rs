//! Levenberg–Marquardt over nalgebra, small and dense: the non-linear least-squares core of the
//! calibration (15 parameters, a few dozen residuals).
//!
//! Written here rather than taken from the `levenberg-marquardt` crate: the problem is tiny, the
//! solve needs a parameter mask (which parameters are free in a stage), residuals that may be
//! undefined (a point behind the camera ⇒ the step is refused), and the Jacobian afterwards for
//! the covariance; a 100-line loop does all of that without a trait adapter.

use nalgebra::{DMatrix, DVector};

/// Settings of [`minimise`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmOptions {
    /// Most outer iterations.
    pub max_iterations: usize,
    /// Stop when the relative decrease of the cost is below this.
    pub cost_tolerance: f64,
    /// Stop when the step is below this, relative to the parameter scales.
    pub step_tolerance: f64,
}

impl Default for LmOptions {
    fn default() -> Self {
        Self { max_iterations: 200, cost_tolerance: 1e-14, step_tolerance: 1e-12 }
    }
}

/// What [`minimise`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct LmResult {
    /// The parameters at the minimum.
    pub x: DVector<f64>,
    /// ½‖r‖² at `x`.
    pub cost: f64,
    /// Iterations used.
    pub iterations: usize,
}

/// Central-difference Jacobian of `f` at `x` over the columns marked in `free` (other columns
/// are zero); `None` where `f` is undefined near `x`.
pub fn jacobian<F>(f: &mut F, x: &DVector<f64>, free: &[bool], steps: &DVector<f64>) -> Option<DMatrix<f64>>
where
    F: FnMut(&DVector<f64>) -> Option<DVector<f64>>,
{
    let r0 = f(x)?;
    let mut j = DMatrix::<f64>::zeros(r0.len(), x.len());
    let mut xp = x.clone();
    for i in (0..x.len()).filter(|&i| free[i]) {
        let h = steps[i];
        xp[i] = x[i] + h;
        let rp = f(&xp)?;
        xp[i] = x[i] - h;
        let rm = f(&xp)?;
        xp[i] = x[i];
        j.set_column(i, &((rp - rm) / (2.0 * h)));
    }
    Some(j)
}

/// Minimises ½‖f(x)‖² over the parameters marked in `free`, from `x0`. `steps` are the
/// finite-difference steps (and the scales of the Marquardt damping). Returns `None` when `f` is
/// undefined at `x0`.
pub fn minimise<F>(
    mut f: F,
    x0: &DVector<f64>,
    free: &[bool],
    steps: &DVector<f64>,
    opts: &LmOptions,
) -> Option<LmResult>
where
    F: FnMut(&DVector<f64>) -> Option<DVector<f64>>,
{
    let idx: Vec<usize> = (0..x0.len()).filter(|&i| free[i]).collect();
    let mut x = x0.clone();
    let mut r = f(&x)?;
    let mut cost = 0.5 * r.norm_squared();
    let mut lambda = 1e-3;
    let mut iterations = 0;
    while iterations < opts.max_iterations && !idx.is_empty() {
        iterations += 1;
        let Some(jfull) = jacobian(&mut f, &x, free, steps) else { break };
        let j = jfull.select_columns(&idx);
        let jtj = j.transpose() * &j;
        let g = j.transpose() * &r;
        let mut improved = false;
        let mut small_step = false;
        for _ in 0..30 {
            let mut a = jtj.clone();
            for k in 0..idx.len() {
                a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
            }
            let Some(delta) = a.cholesky().map(|c| c.solve(&(-&g))) else {
                lambda *= 10.0;
                continue;
            };
            let mut xn = x.clone();
            for (k, &i) in idx.iter().enumerate() {
                xn[i] += delta[k];
            }
            let scaled = idx.iter().enumerate().map(|(k, &i)| (delta[k] / steps[i]).powi(2)).sum::<f64>().sqrt() * 1e-6;
            match f(&xn) {
                Some(rn) if rn.iter().all(|v| v.is_finite()) && 0.5 * rn.norm_squared() < cost => {
                    let new_cost = 0.5 * rn.norm_squared();
                    let rel = (cost - new_cost) / cost.max(f64::MIN_POSITIVE);
                    x = xn;
                    r = rn;
                    cost = new_cost;
                    lambda = (lambda * 0.3).max(1e-12);
                    improved = true;
                    small_step = rel < opts.cost_tolerance || scaled < opts.step_tolerance;
                    break;
                }
                _ => {
                    lambda *= 10.0;
                    if scaled < opts.step_tolerance {
                        small_step = true;
                        break;
                    }
                }
            }
        }
        if !improved || small_step || cost == 0.0 {
            break;
        }
    }
    Some(LmResult { x, cost, iterations })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_rosenbrock_and_respects_the_mask() {
        let f = |x: &DVector<f64>| Some(DVector::from_vec(vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0], x[2] - 5.0]));
        let x0 = DVector::from_vec(vec![-1.2, 1.0, 0.0]);
        let steps = DVector::from_element(3, 1e-6);
        let res = minimise(f, &x0, &[true, true, false], &steps, &LmOptions::default()).unwrap();
        assert!((res.x[0] - 1.0).abs() < 1e-6 && (res.x[1] - 1.0).abs() < 1e-6, "{}", res.x);
        assert_eq!(res.x[2], 0.0);
        let res = minimise(f, &x0, &[true, true, true], &steps, &LmOptions::default()).unwrap();
        assert!((res.x[2] - 5.0).abs() < 1e-9);
    }

    #[test]
    fn undefined_start_is_none_and_undefined_steps_are_refused() {
        let f = |x: &DVector<f64>| if x[0] < 0.5 { None } else { Some(DVector::from_vec(vec![x[0] - 0.2])) };
        let steps = DVector::from_element(1, 1e-6);
        assert!(minimise(f, &DVector::from_vec(vec![0.0]), &[true], &steps, &LmOptions::default()).is_none());
        let res = minimise(f, &DVector::from_vec(vec![2.0]), &[true], &steps, &LmOptions::default()).unwrap();
        assert!(res.x[0] >= 0.5 && res.x[0] < 0.51, "{}", res.x);
    }
}
