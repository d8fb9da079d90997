//! CLEAR-MOT events, frame by frame, exactly as py-motmetrics 1.4.0's `MOTAccumulator.update`
//! makes them (with its default `max_switch_time` = ∞).

use super::assign::min_cost_partial;
use super::{Counts, MetricsError};

/// How one ground-truth object fared over the frames it is in.
#[derive(Debug, Clone, Copy, Default)]
struct ObjectHistory {
    /// Frames in which it is present.
    present: usize,
    /// Frames in which it was matched (MATCH or SWITCH).
    tracked: usize,
    /// Times it was tracked again after being lost (motmetrics' `num_fragmentations`).
    fragmentations: usize,
    /// Whether it has been tracked at least once.
    ever_tracked: bool,
    /// Whether it has been missed since it was last tracked.
    lost: bool,
}

/// The accumulator's state: which hypothesis each object was last paired with, and back.
pub(super) struct Accumulator {
    /// motmetrics' `m`: object → its last hypothesis (kept while the object is missed).
    pairing: Vec<Option<usize>>,
    /// motmetrics' `res_m`: hypothesis → the object it was last assigned to in step 2.
    reverse: Vec<Option<usize>>,
    /// motmetrics' `last_match` keys: objects that have been matched.
    object_matched: Vec<bool>,
    /// motmetrics' `hypHistory` keys: hypotheses that have been matched.
    hypothesis_matched: Vec<bool>,
    /// Whether each hypothesis id occurred (for NT).
    hypothesis_seen: Vec<bool>,
    objects: Vec<ObjectHistory>,
    counts: Counts,
}

impl Accumulator {
    pub(super) fn new(objects: usize, hypotheses: usize) -> Self {
        Self {
            pairing: vec![None; objects],
            reverse: vec![None; hypotheses],
            object_matched: vec![false; objects],
            hypothesis_matched: vec![false; hypotheses],
            hypothesis_seen: vec![false; hypotheses],
            objects: vec![ObjectHistory::default(); objects],
            counts: Counts::default(),
        }
    }

    /// One frame: the dense ids present and their distances (`None`: may not pair), row-major
    /// objects × hypotheses.
    pub(super) fn update(
        &mut self,
        gt: &[usize],
        hyp: &[usize],
        distances: &[Option<f64>],
    ) -> Result<(), MetricsError> {
        let cols = hyp.len();
        let mut gt_done = vec![false; gt.len()];
        let mut hyp_done = vec![false; cols];
        if !gt.is_empty() && !hyp.is_empty() {
            // 1. keep last frame's pairs that may still pair
            for (i, &o) in gt.iter().enumerate() {
                let Some(h) = self.pairing[o] else { continue };
                let Some(j) = hyp.iter().position(|&x| x == h) else { continue };
                if hyp_done[j] {
                    continue;
                }
                if let Some(d) = distances[i * cols + j] {
                    (gt_done[i], hyp_done[j]) = (true, true);
                    self.object_matched[o] = true;
                    self.hypothesis_matched[h] = true;
                    self.counts.num_matches += 1;
                    self.counts.total_distance += d;
                }
            }
            // 2. minimum-cost assignment of the rest (masked rows and columns stay in the matrix)
            let masked: Vec<Option<f64>> = distances
                .iter()
                .enumerate()
                .map(|(k, &d)| d.filter(|_| !gt_done[k / cols] && !hyp_done[k % cols]))
                .collect();
            for (i, j) in min_cost_partial(gt.len(), cols, &masked)? {
                let Some(d) = masked[i * cols + j] else { continue };
                let (o, h) = (gt[i], hyp[j]);
                let switch = self.pairing[o].is_some_and(|p| p != h);
                if switch && !self.hypothesis_matched[h] {
                    self.counts.num_ascend += 1;
                }
                if self.reverse[h].is_some_and(|p| p != o) {
                    if !self.object_matched[o] {
                        self.counts.num_migrate += 1;
                    }
                    self.counts.num_transfer += 1;
                }
                self.hypothesis_matched[h] = true;
                self.object_matched[o] = true;
                if switch {
                    self.counts.num_switches += 1;
                } else {
                    self.counts.num_matches += 1;
                }
                self.counts.total_distance += d;
                (gt_done[i], hyp_done[j]) = (true, true);
                self.pairing[o] = Some(h);
                self.reverse[h] = Some(o);
            }
        }
        // 3. objects left are misses, 4. hypotheses left are false positives
        for (&o, &tracked) in gt.iter().zip(&gt_done) {
            self.record(o, tracked);
        }
        self.counts.num_misses += gt_done.iter().filter(|&&done| !done).count();
        self.counts.num_false_positives += hyp_done.iter().filter(|&&done| !done).count();
        self.counts.num_objects += gt.len();
        self.counts.num_predictions += hyp.len();
        for &h in hyp {
            self.hypothesis_seen[h] = true;
        }
        Ok(())
    }

    fn record(&mut self, object: usize, tracked: bool) {
        let o = &mut self.objects[object];
        o.present += 1;
        if tracked {
            o.tracked += 1;
            if o.lost {
                o.fragmentations += 1;
            }
            (o.ever_tracked, o.lost) = (true, false);
        } else if o.ever_tracked {
            o.lost = true;
        }
    }

    /// The counts, with the per-object ones (MT/PT/ML, fragmentations) filled in.
    pub(super) fn finish(mut self) -> Counts {
        for o in self.objects.iter().filter(|o| o.present > 0) {
            let ratio = o.tracked as f64 / o.present as f64;
            if ratio >= 0.8 {
                self.counts.mostly_tracked += 1;
            } else if ratio >= 0.2 {
                self.counts.partially_tracked += 1;
            } else {
                self.counts.mostly_lost += 1;
            }
            self.counts.num_fragmentations += o.fragmentations;
            self.counts.num_unique_objects += 1;
        }
        self.counts.num_unique_tracks = self.hypothesis_seen.iter().filter(|&&s| s).count();
        self.counts
    }
}
