//! HOTA (Luiten et al. 2021), exactly as TrackEval 1.3.0's `HOTA.eval_sequence` computes it: a
//! first pass over the frames measures how well each pair of ids aligns over the whole sequence;
//! a second pass matches each frame by similarity weighted with that alignment and counts, for
//! every α, the detection (TP/FN/FP) and association results.

use super::assign::min_cost;
use super::{HotaCounts, MetricsError};
use std::collections::{BTreeMap, HashMap};

/// The number of localisation thresholds α.
pub const ALPHAS: usize = 19;

/// The `i`-th threshold α: 0.05, 0.10, …, 0.95 (as `np.arange(0.05, 0.99, 0.05)`).
pub fn alpha(i: usize) -> f64 {
    0.05 + i as f64 * 0.05
}

/// First pass: the alignment of every pair of ids.
pub(super) struct Accumulator {
    /// Σ over frames of the pair's similarity, normalised as a soft IoU (TrackEval's
    /// `potential_matches_count`).
    potential: HashMap<(usize, usize), f64>,
    gt_frames: Vec<f64>,
    hyp_frames: Vec<f64>,
}

impl Accumulator {
    pub(super) fn new(gt_ids: usize, hyp_ids: usize) -> Self {
        Self { potential: HashMap::new(), gt_frames: vec![0.0; gt_ids], hyp_frames: vec![0.0; hyp_ids] }
    }

    /// One frame's similarities, row-major gt × hypotheses.
    pub(super) fn add_alignment(&mut self, gt: &[usize], hyp: &[usize], similarity: &[f64]) {
        let cols = hyp.len();
        let row_sum: Vec<f64> = similarity.chunks(cols.max(1)).map(|r| r.iter().sum()).collect();
        let col_sum: Vec<f64> = (0..cols).map(|j| (0..gt.len()).map(|i| similarity[i * cols + j]).sum()).collect();
        for (i, &o) in gt.iter().enumerate() {
            for (j, &h) in hyp.iter().enumerate() {
                let s = similarity[i * cols + j];
                let denom = col_sum[j] + row_sum[i] - s;
                if denom > f64::EPSILON && s != 0.0 {
                    *self.potential.entry((o, h)).or_default() += s / denom;
                }
            }
        }
        for &o in gt {
            self.gt_frames[o] += 1.0;
        }
        for &h in hyp {
            self.hyp_frames[h] += 1.0;
        }
    }

    /// Ends the first pass.
    pub(super) fn into_scoring(self) -> Scoring {
        Scoring { alignment: self, matches: BTreeMap::new(), counts: HotaCounts::default() }
    }

    /// TrackEval's `global_alignment_score` of a pair.
    fn alignment(&self, o: usize, h: usize) -> f64 {
        let p = self.potential.get(&(o, h)).copied().unwrap_or(0.0);
        p / (self.gt_frames[o] + self.hyp_frames[h] - p)
    }
}

/// Second pass: per-frame matching and counts.
pub(super) struct Scoring {
    alignment: Accumulator,
    /// For each pair, in how many frames it was matched at each α.
    matches: BTreeMap<(usize, usize), [u64; ALPHAS]>,
    counts: HotaCounts,
}

impl Scoring {
    /// One frame's similarities, row-major gt × hypotheses.
    pub(super) fn score_frame(&mut self, gt: &[usize], hyp: &[usize], similarity: &[f64]) -> Result<(), MetricsError> {
        let (rows, cols) = (gt.len() as u64, hyp.len() as u64);
        if gt.is_empty() || hyp.is_empty() {
            for a in 0..ALPHAS {
                self.counts.fp[a] += cols;
                self.counts.fn_[a] += rows;
            }
            return Ok(());
        }
        let n = hyp.len();
        let score: Vec<f64> = similarity
            .iter()
            .enumerate()
            .map(|(k, s)| -(self.alignment.alignment(gt[k / n], hyp[k % n]) * s))
            .collect();
        let pairs = min_cost(gt.len(), n, &score)?;
        for a in 0..ALPHAS {
            let threshold = alpha(a) - f64::EPSILON;
            let mut matched = 0;
            for &(i, j) in &pairs {
                let s = similarity[i * n + j];
                if s >= threshold {
                    matched += 1;
                    self.counts.loc_sum[a] += s;
                    self.matches.entry((gt[i], hyp[j])).or_insert([0; ALPHAS])[a] += 1;
                }
            }
            self.counts.tp[a] += matched;
            self.counts.fn_[a] += rows - matched;
            self.counts.fp[a] += cols - matched;
        }
        Ok(())
    }

    /// The association sums (AssA, AssRe, AssPr before division by TP).
    pub(super) fn finish(mut self) -> HotaCounts {
        let (gt_frames, hyp_frames) = (&self.alignment.gt_frames, &self.alignment.hyp_frames);
        for (&(o, h), per_alpha) in &self.matches {
            for (a, &m) in per_alpha.iter().enumerate() {
                let m = m as f64;
                self.counts.ass_sum[a] += m * m / (gt_frames[o] + hyp_frames[h] - m).max(1.0);
                self.counts.ass_re_sum[a] += m * m / gt_frames[o].max(1.0);
                self.counts.ass_pr_sum[a] += m * m / hyp_frames[h].max(1.0);
            }
        }
        self.counts
    }
}
