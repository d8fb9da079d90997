//! Convex refinement through `clarabel`: least squares under box constraints, the building block
//! of the calibration's physical-bounds / trust-region step.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
use nalgebra::{DMatrix, DVector};

/// Why a convex programme did not give an answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QpError {
    /// The matrices and vectors do not fit together.
    #[error("dimensions do not agree: {0}")]
    Dimensions(String),
    /// A NaN or infinity where a finite number is needed.
    #[error("non-finite value in {0}")]
    NonFinite(&'static str),
    /// A variable whose lower bound is above its upper bound.
    #[error("lower bound above upper bound for variable {index} ({lo} > {hi})")]
    EmptyBox {
        /// The variable.
        index: usize,
        /// Its lower bound.
        lo: f64,
        /// Its upper bound.
        hi: f64,
    },
    /// Clarabel refused the problem.
    #[error("clarabel could not set up the problem: {0}")]
    Setup(String),
    /// Clarabel ran but did not solve it (infeasible, iteration limit).
    #[error("clarabel stopped with status {0}")]
    NotSolved(String),
}

/// Solves `min ‖A x − b‖²` subject to `lo ≤ x ≤ hi` (use ±∞ for an open side).
///
/// Written as the QP `min ½ xᵀ(2AᵀA)x − (2Aᵀb)ᵀx` with the bounds as non-negative slacks, and
/// solved by clarabel's interior-point method.
pub fn bounded_least_squares(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    lo: &DVector<f64>,
    hi: &DVector<f64>,
) -> Result<DVector<f64>, QpError> {
    let none = DMatrix::<f64>::zeros(0, a.ncols());
    constrained_least_squares(a, b, lo, hi, &none, &DVector::zeros(0))
}

/// Solves `min ‖A x − b‖²` subject to `lo ≤ x ≤ hi` and the linear inequalities `G x ≤ h`
/// (one row each), by clarabel.
pub fn constrained_least_squares(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    lo: &DVector<f64>,
    hi: &DVector<f64>,
    g_rows: &DMatrix<f64>,
    h_rows: &DVector<f64>,
) -> Result<DVector<f64>, QpError> {
    let n = a.ncols();
    if a.nrows() != b.len() || lo.len() != n || hi.len() != n || g_rows.ncols() != n || g_rows.nrows() != h_rows.len() {
        return Err(QpError::Dimensions(format!(
            "A is {}x{}, b has {}, bounds have {} and {}, G is {}x{}, h has {}",
            a.nrows(),
            n,
            b.len(),
            lo.len(),
            hi.len(),
            g_rows.nrows(),
            g_rows.ncols(),
            h_rows.len()
        )));
    }
    if a.iter().any(|v| !v.is_finite()) {
        return Err(QpError::NonFinite("A"));
    }
    if b.iter().any(|v| !v.is_finite()) {
        return Err(QpError::NonFinite("b"));
    }
    if lo.iter().chain(hi.iter()).any(|v| v.is_nan()) {
        return Err(QpError::NonFinite("bounds"));
    }
    if g_rows.iter().chain(h_rows.iter()).any(|v| !v.is_finite()) {
        return Err(QpError::NonFinite("G or h"));
    }
    for i in 0..n {
        if lo[i] > hi[i] {
            return Err(QpError::EmptyBox { index: i, lo: lo[i], hi: hi[i] });
        }
    }

    let ata = a.transpose() * a * 2.0;
    let q: Vec<f64> = (-(a.transpose() * b) * 2.0).iter().copied().collect();
    let p = upper_triangle_csc(&ata);

    // Bounds as rows of G x + s = h, s ≥ 0:  x_i ≤ hi_i  and  −x_i ≤ −lo_i (finite sides only),
    // then the general rows.
    let mut rows: Vec<(usize, f64, f64)> = Vec::new(); // (variable, sign, rhs)
    for i in 0..n {
        if hi[i].is_finite() {
            rows.push((i, 1.0, hi[i]));
        }
        if lo[i].is_finite() {
            rows.push((i, -1.0, -lo[i]));
        }
    }
    let m = rows.len() + g_rows.nrows();
    let mut g = DMatrix::<f64>::zeros(m, n);
    let mut h = Vec::with_capacity(m);
    for (r, &(i, sign, rhs)) in rows.iter().enumerate() {
        g[(r, i)] = sign;
        h.push(rhs);
    }
    for r in 0..g_rows.nrows() {
        g.row_mut(rows.len() + r).copy_from(&g_rows.row(r));
        h.push(h_rows[r]);
    }
    let g = dense_csc(&g);
    let cones = if m == 0 { vec![] } else { vec![NonnegativeConeT(m)] };

    let settings = DefaultSettings::<f64> { verbose: false, ..DefaultSettings::default() };
    let mut solver =
        DefaultSolver::new(&p, &q, &g, &h, &cones, settings).map_err(|e| QpError::Setup(format!("{e:?}")))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(DVector::from_vec(solver.solution.x.clone())),
        other => Err(QpError::NotSolved(format!("{other:?}"))),
    }
}

/// Column-compressed copy of the upper triangle of a symmetric matrix (what clarabel wants for P).
pub fn upper_triangle_csc(m: &DMatrix<f64>) -> CscMatrix<f64> {
    csc_where(m, |r, c| r <= c)
}

/// Column-compressed copy of a dense matrix, zeros left out.
pub fn dense_csc(m: &DMatrix<f64>) -> CscMatrix<f64> {
    csc_where(m, |_, _| true)
}

fn csc_where(m: &DMatrix<f64>, keep: impl Fn(usize, usize) -> bool) -> CscMatrix<f64> {
    let (nr, nc) = m.shape();
    let mut colptr = Vec::with_capacity(nc + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for c in 0..nc {
        for r in 0..nr {
            let v = m[(r, c)];
            if v != 0.0 && keep(r, c) {
                rowval.push(r);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(nr, nc, colptr, rowval, nzval)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separable_problem_is_clamped_least_squares() {
        // diag(1, 2, 3) x ≈ (5, −4, 0.3): unconstrained x = (5, −2, 0.1); the box [−1, 1] clamps it.
        let a = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 2.0, 3.0]));
        let b = DVector::from_vec(vec![5.0, -4.0, 0.3]);
        let lo = DVector::from_element(3, -1.0);
        let hi = DVector::from_element(3, 1.0);
        let x = bounded_least_squares(&a, &b, &lo, &hi).unwrap();
        for (got, want) in x.iter().zip([1.0, -1.0, 0.1]) {
            assert!((got - want).abs() < 1e-6, "{x}");
        }
    }

    #[test]
    fn coupled_problem_matches_hand_solution() {
        // min (x+y−2)² + (x−y)² + (y−3)² subject to y ≤ 1.
        // Free optimum: x = y = 5/3 (violates y ≤ 1). With y = 1 active: ∂/∂x = 2(x−1) + 2(x−1) = 0 → x = 1,
        // and the multiplier of y ≤ 1 is −∂f/∂y = −(2(x+y−2) − 2(x−y) + 2(y−3)) = 4 ≥ 0: optimal.
        let a = DMatrix::from_row_slice(3, 2, &[1.0, 1.0, 1.0, -1.0, 0.0, 1.0]);
        let b = DVector::from_vec(vec![2.0, 0.0, 3.0]);
        let lo = DVector::from_element(2, f64::NEG_INFINITY);
        let hi = DVector::from_vec(vec![f64::INFINITY, 1.0]);
        let x = bounded_least_squares(&a, &b, &lo, &hi).unwrap();
        assert!((x[0] - 1.0).abs() < 1e-6 && (x[1] - 1.0).abs() < 1e-6, "{x}");

        // Without the bound, the normal equations' answer.
        let hi = DVector::from_element(2, f64::INFINITY);
        let x = bounded_least_squares(&a, &b, &lo, &hi).unwrap();
        assert!((x[0] - 1.0).abs() < 1e-6 && (x[1] - 5.0 / 3.0).abs() < 1e-6, "{x}");
    }

    #[test]
    fn bad_input_is_an_error() {
        let a = DMatrix::from_element(2, 2, 1.0);
        let b = DVector::from_vec(vec![1.0, f64::NAN]);
        let lo = DVector::from_element(2, 0.0);
        let hi = DVector::from_element(2, 1.0);
        assert_eq!(bounded_least_squares(&a, &b, &lo, &hi), Err(QpError::NonFinite("b")));
        let b = DVector::from_vec(vec![1.0, 1.0]);
        let hi2 = DVector::from_vec(vec![1.0, -1.0]);
        assert!(matches!(bounded_least_squares(&a, &b, &lo, &hi2), Err(QpError::EmptyBox { index: 1, .. })));
        assert!(matches!(bounded_least_squares(&a, &DVector::zeros(3), &lo, &hi), Err(QpError::Dimensions(_))));
    }

    #[test]
    fn general_inequality_is_respected() {
        // min (x−2)² + (y−2)² subject to x + y ≤ 1: the projection onto the half-plane, (½, ½).
        let a = DMatrix::identity(2, 2);
        let b = DVector::from_vec(vec![2.0, 2.0]);
        let open = DVector::from_element(2, f64::INFINITY);
        let g = DMatrix::from_row_slice(1, 2, &[1.0, 1.0]);
        let x = constrained_least_squares(&a, &b, &(-&open), &open, &g, &DVector::from_vec(vec![1.0])).unwrap();
        assert!((x[0] - 0.5).abs() < 1e-6 && (x[1] - 0.5).abs() < 1e-6, "{x}");
        let bad = DMatrix::from_row_slice(1, 2, &[f64::NAN, 1.0]);
        assert!(matches!(
            constrained_least_squares(&a, &b, &(-&open), &open, &bad, &DVector::from_vec(vec![1.0])),
            Err(QpError::NonFinite(_))
        ));
    }
}
