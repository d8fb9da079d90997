//! Assignment over cost matrices, in buffers sized once: the Hungarian algorithm (shortest
//! augmenting paths with potentials, O(n² m)) for the optimal stages, and greedy nearest
//! neighbour for the last one.
//!
//! Written here rather than taken from a crate because the per-frame loop must not allocate and
//! the well-kept crates (`pathfinding::kuhn_munkres`, `lapjv`, `lsap`) allocate their work space on
//! every call; the tests check this one against `lsap` (scipy's `linear_sum_assignment`, which the
//! metrics use) on random dense and gated matrices.

/// The cost given to a pair that a gate forbids. Large but finite, so that the solver's
/// arithmetic stays exact enough; pairs at or above it are never returned.
pub const FORBIDDEN: f64 = 1e9;

/// A dense row-major cost matrix (rows = tracks, columns = detections) that reuses its buffer.
#[derive(Debug, Clone, Default)]
pub struct CostMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl CostMatrix {
    /// An empty matrix whose buffer holds `rows × cols` entries without growing.
    pub fn with_capacity(rows: usize, cols: usize) -> Self {
        Self { rows: 0, cols: 0, data: Vec::with_capacity(rows * cols) }
    }

    /// Refill as a `rows × cols` matrix with `cost(row, col)`; entries that are not finite or
    /// not below [`FORBIDDEN`] become [`FORBIDDEN`]. Allocates only past the capacity.
    pub fn fill(&mut self, rows: usize, cols: usize, mut cost: impl FnMut(usize, usize) -> f64) {
        self.rows = rows;
        self.cols = cols;
        self.data.clear();
        for r in 0..rows {
            for c in 0..cols {
                let x = cost(r, c);
                self.data.push(if x.is_finite() && x < FORBIDDEN { x } else { FORBIDDEN });
            }
        }
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The cost of pairing `row` with `col` ([`FORBIDDEN`] outside the matrix).
    pub fn get(&self, row: usize, col: usize) -> f64 {
        if row < self.rows && col < self.cols {
            self.data[row * self.cols + col]
        } else {
            FORBIDDEN
        }
    }
}

/// Work space for the Hungarian algorithm and for greedy matching; holds the pairs of the last
/// solve.
///
/// The Hungarian solve first splits the matrix into the connected components of its allowed
/// pairs (union–find) and solves each alone: the optimum is the same (components share no
/// allowed pair), and a frame of many well-separated objects costs O(n) instead of O(n³).
#[derive(Debug, Clone, Default)]
pub struct Assigner {
    work: Work,
    parent: Vec<usize>,
    component: Vec<usize>,
    offsets: Vec<usize>,
    members: Vec<usize>,
    row_taken: Vec<bool>,
    col_taken: Vec<bool>,
    candidates: Vec<(f64, usize, usize)>,
    pairs: Vec<(usize, usize)>,
}

/// The shortest-augmenting-path solver's buffers.
#[derive(Debug, Clone, Default)]
struct Work {
    u: Vec<f64>,
    v: Vec<f64>,
    minv: Vec<f64>,
    p: Vec<usize>,
    way: Vec<usize>,
    used: Vec<bool>,
}

impl Assigner {
    /// Work space for matrices up to `n × n` (larger ones grow it once).
    pub fn with_capacity(n: usize) -> Self {
        let k = n + 1;
        let work = Work {
            u: Vec::with_capacity(k),
            v: Vec::with_capacity(k),
            minv: Vec::with_capacity(k),
            p: Vec::with_capacity(k),
            way: Vec::with_capacity(k),
            used: Vec::with_capacity(k),
        };
        Self {
            work,
            parent: Vec::with_capacity(2 * n),
            component: Vec::with_capacity(2 * n),
            offsets: Vec::with_capacity(2 * n + 1),
            members: Vec::with_capacity(2 * n),
            row_taken: Vec::with_capacity(n),
            col_taken: Vec::with_capacity(n),
            candidates: Vec::with_capacity(n * n),
            pairs: Vec::with_capacity(n),
        }
    }

    /// The minimum-cost assignment of `cost` — the most allowed pairs, and among those the
    /// cheapest — as (row, col) pairs sorted by row, leaving out pairs whose cost is
    /// [`FORBIDDEN`] (or `max_cost` and above).
    pub fn hungarian(&mut self, cost: &CostMatrix, max_cost: f64) -> &[(usize, usize)] {
        self.pairs.clear();
        let (rows, cols) = (cost.rows(), cost.cols());
        if rows == 0 || cols == 0 {
            return &self.pairs;
        }
        self.components(cost);
        // members: rows as 0..rows, columns as rows..rows + cols, grouped by component
        let (mut rs, mut cs) = (0usize, 0usize);
        for k in 0..self.offsets.len().saturating_sub(1) {
            let group = &self.members[self.offsets[k]..self.offsets[k + 1]];
            // rows come first in each group (members were added rows first)
            let split = group.partition_point(|&m| m < rows);
            let (group_rows, group_cols) = group.split_at(split);
            rs += group_rows.len();
            cs += group_cols.len();
            match (group_rows, group_cols) {
                ([], _) | (_, []) => {}
                ([r], [c]) => self.pairs.push((*r, c - rows)),
                _ => solve_component(&mut self.work, cost, group_rows, group_cols, rows, &mut self.pairs),
            }
        }
        debug_assert_eq!((rs, cs), (rows, cols));
        let limit = max_cost.min(FORBIDDEN);
        self.pairs.retain(|&(r, c)| cost.get(r, c) < limit);
        self.pairs.sort_unstable();
        &self.pairs
    }

    /// Greedy nearest neighbour: repeatedly the cheapest pair whose row and column are both
    /// free, among pairs below `max_cost` (and [`FORBIDDEN`]); sorted by row.
    pub fn greedy(&mut self, cost: &CostMatrix, max_cost: f64) -> &[(usize, usize)] {
        self.pairs.clear();
        self.candidates.clear();
        let limit = max_cost.min(FORBIDDEN);
        for r in 0..cost.rows() {
            for c in 0..cost.cols() {
                let x = cost.get(r, c);
                if x < limit {
                    self.candidates.push((x, r, c));
                }
            }
        }
        // total order on (cost, row, col): ties go to the lower row, then the lower column
        self.candidates.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        reset(&mut self.row_taken, cost.rows(), false);
        reset(&mut self.col_taken, cost.cols(), false);
        for &(_, r, c) in &self.candidates {
            if !self.row_taken[r] && !self.col_taken[c] {
                self.row_taken[r] = true;
                self.col_taken[c] = true;
                self.pairs.push((r, c));
            }
        }
        self.pairs.sort_unstable();
        &self.pairs
    }

    /// Group rows and columns into the connected components of the allowed pairs: fills
    /// `members` (rows before columns within a group, each ascending) and `offsets`.
    fn components(&mut self, cost: &CostMatrix) {
        let (rows, cols) = (cost.rows(), cost.cols());
        let n = rows + cols;
        self.parent.clear();
        self.parent.extend(0..n);
        for r in 0..rows {
            for c in 0..cols {
                if cost.get(r, c) < FORBIDDEN {
                    let (a, b) = (find(&mut self.parent, r), find(&mut self.parent, rows + c));
                    if a != b {
                        self.parent[a.max(b)] = a.min(b);
                    }
                }
            }
        }
        // compact component numbers in order of their smallest member, then a counting sort
        reset(&mut self.component, n, usize::MAX);
        reset(&mut self.offsets, 1, 0);
        let mut count = 0;
        for x in 0..n {
            let root = find(&mut self.parent, x);
            if self.component[root] == usize::MAX {
                self.component[root] = count;
                count += 1;
                self.offsets.push(0);
            }
            let k = self.component[root];
            self.component[x] = k;
            self.offsets[k + 1] += 1;
        }
        for k in 0..count {
            self.offsets[k + 1] += self.offsets[k];
        }
        reset(&mut self.members, n, 0);
        // reuse `parent` as the fill cursor of each component
        self.parent.clear();
        self.parent.extend_from_slice(&self.offsets[..count]);
        for x in 0..n {
            let k = self.component[x];
            self.members[self.parent[k]] = x;
            self.parent[k] += 1;
        }
    }
}

/// The root of `x`, halving the path on the way.
fn find(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

/// Solve one component: `group_rows` are row indices, `group_cols` column indices offset by
/// `rows`; pushes the pairs (as matrix indices).
fn solve_component(
    work: &mut Work,
    cost: &CostMatrix,
    group_rows: &[usize],
    group_cols: &[usize],
    rows: usize,
    pairs: &mut Vec<(usize, usize)>,
) {
    let (n, m) = (group_rows.len(), group_cols.len());
    let at = |i: usize, j: usize| cost.get(group_rows[i], group_cols[j] - rows);
    if n <= m {
        work.solve(n, m, at);
        for j in 1..=m {
            if work.p[j] != 0 {
                pairs.push((group_rows[work.p[j] - 1], group_cols[j - 1] - rows));
            }
        }
    } else {
        work.solve(m, n, |i, j| at(j, i));
        for j in 1..=n {
            if work.p[j] != 0 {
                pairs.push((group_rows[j - 1], group_cols[work.p[j] - 1] - rows));
            }
        }
    }
}

impl Work {
    /// Shortest augmenting paths for an `n × m` problem with n ≤ m and finite costs `a(i, j)`
    /// (0-based); leaves in `p[j]` (1-based column j) the 1-based row assigned to it, 0 if none.
    fn solve(&mut self, n: usize, m: usize, a: impl Fn(usize, usize) -> f64) {
        reset(&mut self.u, n + 1, 0.0);
        reset(&mut self.v, m + 1, 0.0);
        reset(&mut self.p, m + 1, 0);
        reset(&mut self.way, m + 1, 0);
        for i in 1..=n {
            self.p[0] = i;
            let mut j0 = 0usize;
            reset(&mut self.minv, m + 1, f64::INFINITY);
            reset(&mut self.used, m + 1, false);
            loop {
                self.used[j0] = true;
                let i0 = self.p[j0];
                let mut delta = f64::INFINITY;
                let mut j1 = 0usize;
                for j in 1..=m {
                    if !self.used[j] {
                        let cur = a(i0 - 1, j - 1) - self.u[i0] - self.v[j];
                        if cur < self.minv[j] {
                            self.minv[j] = cur;
                            self.way[j] = j0;
                        }
                        if self.minv[j] < delta {
                            delta = self.minv[j];
                            j1 = j;
                        }
                    }
                }
                if j1 == 0 {
                    // cannot happen with n ≤ m and finite costs; stop rather than loop
                    return;
                }
                for j in 0..=m {
                    if self.used[j] {
                        self.u[self.p[j]] += delta;
                        self.v[j] -= delta;
                    } else {
                        self.minv[j] -= delta;
                    }
                }
                j0 = j1;
                if self.p[j0] == 0 {
                    break;
                }
            }
            loop {
                let j1 = self.way[j0];
                self.p[j0] = self.p[j1];
                j0 = j1;
                if j0 == 0 {
                    break;
                }
            }
        }
    }
}

/// Set `buffer` to `len` copies of `value`, reusing its memory.
fn reset<T: Copy>(buffer: &mut Vec<T>, len: usize, value: T) {
    buffer.clear();
    buffer.resize(len, value);
}

#[cfg(test)]
mod tests {
    use super::*;
    use vibe_shared::mot_metrics::assign::{min_cost, min_cost_partial};

    /// A small deterministic generator (tests need no randomness crate).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            self.0 >> 33
        }
    }

    fn total(cost: &CostMatrix, pairs: &[(usize, usize)]) -> f64 {
        pairs.iter().map(|&(r, c)| cost.get(r, c)).sum()
    }

    /// The oracle is `lsap` (a port of scipy's `linear_sum_assignment`, through
    /// `vibe_shared::mot_metrics::assign`), the solver the metrics use; ours must reach the same optimum.
    #[test]
    fn agrees_with_scipy_linear_sum_assignment() {
        let mut rng = Lcg(7);
        let mut solver = Assigner::with_capacity(4);
        let mut cost = CostMatrix::with_capacity(4, 4);
        for _ in 0..500 {
            let rows = 1 + (rng.next() % 9) as usize;
            let cols = 1 + (rng.next() % 9) as usize;
            let values: Vec<f64> = (0..rows * cols).map(|_| (rng.next() % 1000) as f64).collect();
            cost.fill(rows, cols, |r, c| values[r * cols + c]);
            let ours = solver.hungarian(&cost, f64::INFINITY).to_vec();
            assert_eq!(ours.len(), rows.min(cols));
            let oracle = min_cost(rows, cols, &values).unwrap();
            assert_eq!(total(&cost, &ours), total(&cost, &oracle), "{rows}x{cols}");
            // a true assignment: no row or column twice
            let mut rs: Vec<_> = ours.iter().map(|p| p.0).collect();
            let mut cs: Vec<_> = ours.iter().map(|p| p.1).collect();
            rs.dedup();
            cs.sort_unstable();
            cs.dedup();
            assert_eq!((rs.len(), cs.len()), (ours.len(), ours.len()));
        }
    }

    /// Gated (sparse) matrices split into components: the same number of pairs and the same total
    /// as the whole matrix solved with the forbidden pairs left out (most pairs first, then least cost).
    #[test]
    fn sparse_matrices_agree_with_scipy_linear_sum_assignment() {
        let mut rng = Lcg(11);
        let mut solver = Assigner::with_capacity(4);
        let mut cost = CostMatrix::default();
        for _ in 0..500 {
            let rows = 1 + (rng.next() % 12) as usize;
            let cols = 1 + (rng.next() % 12) as usize;
            let values: Vec<Option<f64>> = (0..rows * cols)
                .map(|_| if rng.next() % 4 == 0 { Some((rng.next() % 1000) as f64) } else { None })
                .collect();
            cost.fill(rows, cols, |r, c| values[r * cols + c].unwrap_or(f64::INFINITY));
            let ours = solver.hungarian(&cost, f64::INFINITY).to_vec();
            let oracle = min_cost_partial(rows, cols, &values).unwrap();
            assert_eq!(ours.len(), oracle.len(), "{rows}x{cols}: number of allowed pairs");
            assert_eq!(total(&cost, &ours), total(&cost, &oracle), "{rows}x{cols}");
        }
    }

    #[test]
    fn forbidden_and_capped_pairs_are_left_out() {
        let mut solver = Assigner::with_capacity(2);
        let mut cost = CostMatrix::with_capacity(2, 2);
        cost.fill(2, 3, |r, c| match (r, c) {
            (0, 0) => 0.1,
            (1, 1) => 0.8,
            (1, 2) => f64::NAN,
            _ => f64::INFINITY,
        });
        assert_eq!(cost.get(1, 2), FORBIDDEN);
        assert_eq!(solver.hungarian(&cost, 1.0), &[(0, 0), (1, 1)]);
        assert_eq!(solver.hungarian(&cost, 0.5), &[(0, 0)]);
        assert_eq!(solver.greedy(&cost, 1.0), &[(0, 0), (1, 1)]);
        cost.fill(0, 3, |_, _| 0.0);
        assert!(solver.hungarian(&cost, 1.0).is_empty());
    }

    #[test]
    fn greedy_takes_the_nearest_first() {
        let mut solver = Assigner::default();
        let mut cost = CostMatrix::default();
        // the optimum is (0,1),(1,0) = 2.0; greedy takes (0,0) = 0.5 first, then (1,1) = 3.0
        cost.fill(2, 2, |r, c| [[0.5, 1.0], [1.0, 3.0]][r][c]);
        assert_eq!(solver.greedy(&cost, 10.0), &[(0, 0), (1, 1)]);
        assert_eq!(solver.hungarian(&cost, 10.0), &[(0, 1), (1, 0)]);
    }
}
