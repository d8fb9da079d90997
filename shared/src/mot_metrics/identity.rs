//! The identity metrics' global matching (Ristani et al. 2016, as py-motmetrics'
//! `id_global_assignment`): each ground-truth id is paired with at most one tracker id, over the
//! whole sequence, so that the number of frames in which paired ids match is largest.
//!
//! motmetrics solves it as a min-cost assignment over an (objects + hypotheses)² matrix with
//! dummy rows and columns; its cost is `objects + hypotheses − 2·Σ matched frames`, so the
//! minimum is the maximum-weight bipartite matching of the co-occurrence counts solved here, and
//! IDTP, IDFN = objects − IDTP, IDFP = hypotheses − IDTP are the same numbers.

use super::assign::min_cost;
use super::MetricsError;
use std::collections::{BTreeMap, BTreeSet};

/// For each (object, hypothesis) pair, the frames in which they could have matched.
#[derive(Default)]
pub(super) struct Accumulator {
    together: BTreeMap<(usize, usize), u64>,
}

impl Accumulator {
    /// One frame: a pair counts where its distance allows a match (motmetrics' finite RAW
    /// distances).
    pub(super) fn update(&mut self, gt: &[usize], hyp: &[usize], distances: &[Option<f64>]) {
        for (k, d) in distances.iter().enumerate() {
            if d.is_some() {
                *self.together.entry((gt[k / hyp.len()], hyp[k % hyp.len()])).or_default() += 1;
            }
        }
    }

    /// IDTP: the matched frames of the best one-to-one pairing of ids.
    pub(super) fn finish(self) -> Result<usize, MetricsError> {
        // ids that never co-occur cannot add to the matching: leave them out of the matrix
        let rows: Vec<usize> = self.together.keys().map(|&(o, _)| o).collect::<BTreeSet<_>>().into_iter().collect();
        let cols: Vec<usize> = self.together.keys().map(|&(_, h)| h).collect::<BTreeSet<_>>().into_iter().collect();
        let mut costs = vec![0.0; rows.len() * cols.len()];
        for (&(o, h), &n) in &self.together {
            let (Ok(r), Ok(c)) = (rows.binary_search(&o), cols.binary_search(&h)) else { continue };
            costs[r * cols.len() + c] = -(n as f64);
        }
        let pairs = min_cost(rows.len(), cols.len(), &costs)?;
        Ok(pairs.iter().map(|&(r, c)| -costs[r * cols.len() + c]).sum::<f64>() as usize)
    }
}
