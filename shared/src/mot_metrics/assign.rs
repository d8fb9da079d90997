//! Rectangular minimum-cost assignment, as scipy's `linear_sum_assignment` solves it.
//!
//! The solver is the `lsap` crate, a line-by-line port of scipy's shortest-augmenting-path
//! (Crouse) implementation, so assignments, ties included, are the ones py-motmetrics and
//! TrackEval get from scipy. It takes `f64` costs; `pathfinding`'s Kuhn–Munkres needs `Ord`
//! (integer) weights, which would have meant rounding IoU distances.

use super::MetricsError;

/// The minimum-cost assignment of a dense `rows × cols` cost matrix (row-major): `min(rows,
/// cols)` pairs `(row, col)`, sorted by row. Every cost must be finite.
pub fn min_cost(rows: usize, cols: usize, costs: &[f64]) -> Result<Vec<(usize, usize)>, MetricsError> {
    if rows == 0 || cols == 0 {
        return Ok(Vec::new());
    }
    if costs.len() != rows * cols || !costs.iter().all(|c| c.is_finite()) {
        return Err(MetricsError::Assignment(format!(
            "a {rows}×{cols} cost matrix needs {} finite costs",
            rows * cols
        )));
    }
    let (r, c) = lsap::solve(rows, cols, &costs.to_vec(), false)
        .map_err(|e| MetricsError::Assignment(format!("{e:?} {rows}×{cols} cost matrix")))?;
    Ok(r.into_iter().zip(c).collect())
}

/// The minimum-cost assignment where `None` marks a pair that may not be assigned, as
/// py-motmetrics' `linear_sum_assignment` does it: forbidden pairs get a cost so large that the
/// most pairs possible are assigned first and their total cost is minimised second; the
/// forbidden pairs are then left out of the result.
pub fn min_cost_partial(rows: usize, cols: usize, costs: &[Option<f64>]) -> Result<Vec<(usize, usize)>, MetricsError> {
    let valid = costs.iter().flatten();
    let finite = if costs.iter().all(Option::is_some) {
        costs.iter().flatten().copied().collect::<Vec<_>>()
    } else if let Some(largest) = valid.map(|c| c.abs()).reduce(f64::max) {
        // motmetrics' add_expensive_edges: l = 2 r c + 1 with c = max |cost| + 1, r = min(shape)
        let large = 2.0 * rows.min(cols) as f64 * (largest + 1.0) + 1.0;
        costs.iter().map(|c| c.unwrap_or(large)).collect()
    } else {
        vec![0.0; costs.len()]
    };
    let pairs = min_cost(rows, cols, &finite)?;
    Ok(pairs.into_iter().filter(|&(r, c)| costs[r * cols + c].is_some()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_and_rectangular() {
        // 3×3 with a unique optimum 1 + 2 + 2 = 5 on (0,1), (1,0), (2,2)
        let c = [4.0, 1.0, 3.0, 2.0, 0.0, 5.0, 3.0, 2.0, 2.0];
        assert_eq!(min_cost(3, 3, &c).unwrap(), [(0, 1), (1, 0), (2, 2)]);
        // tall: 3 rows, 2 columns; rows 0 and 2 take the columns
        let c = [1.0, 9.0, 5.0, 5.0, 9.0, 1.0];
        assert_eq!(min_cost(3, 2, &c).unwrap(), [(0, 0), (2, 1)]);
        assert!(min_cost(0, 4, &[]).unwrap().is_empty());
        assert!(min_cost(2, 2, &[1.0, f64::NAN, 0.0, 0.0]).is_err());
        assert!(min_cost(2, 2, &[1.0]).is_err());
    }

    #[test]
    fn forbidden_pairs_maximise_the_count_first() {
        // the cheapest single pair (0,0) would leave row 1 unmatched; two matches win
        let c = [Some(0.1), Some(0.4), Some(0.3), None];
        assert_eq!(min_cost_partial(2, 2, &c).unwrap(), [(0, 1), (1, 0)]);
        // nothing allowed: nothing assigned
        assert!(min_cost_partial(2, 3, &[None; 6]).unwrap().is_empty());
        // a forbidden pair is never returned even when the solver had to use it
        assert_eq!(min_cost_partial(2, 1, &[None, Some(0.2)]).unwrap(), [(1, 0)]);
    }
}
