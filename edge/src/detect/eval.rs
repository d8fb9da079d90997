//! Scoring boxes against reference boxes: one-to-one matching at an IoU threshold, for
//! detector accuracy against ground truth (and, later, int8-vs-fp32 agreement).

use vibe_shared::BBox;

/// IoU a detection needs with a reference box to count as found (the MOTChallenge convention).
pub const MATCH_IOU: f64 = 0.5;

/// Matched, detected and reference box counts, summed over frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MatchCounts {
    /// Detections matched to a reference box.
    pub matched: usize,
    /// Detections.
    pub detected: usize,
    /// Reference boxes.
    pub reference: usize,
}

impl MatchCounts {
    /// Matched / reference (1 when there is no reference box).
    pub fn recall(&self) -> f64 {
        if self.reference == 0 {
            1.0
        } else {
            self.matched as f64 / self.reference as f64
        }
    }

    /// Matched / detected (1 when nothing was detected).
    pub fn precision(&self) -> f64 {
        if self.detected == 0 {
            1.0
        } else {
            self.matched as f64 / self.detected as f64
        }
    }

    /// Harmonic mean of precision and recall (0 when both are 0).
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r == 0.0 {
            0.0
        } else {
            2.0 * p * r / (p + r)
        }
    }

    /// Adds one frame's matching of `detections` against `reference`.
    pub fn add_frame(&mut self, detections: &[BBox], reference: &[BBox], iou: f64) {
        self.add_frame_with_ignored(detections, reference, &[], iou);
    }

    /// As [`add_frame`](Self::add_frame), with `ignored` reference boxes (ground truth marked
    /// "do not score", MOTChallenge conf 0) matched together with `reference`: a detection
    /// matched to an ignored box counts neither as a match nor as a detection.
    pub fn add_frame_with_ignored(&mut self, detections: &[BBox], reference: &[BBox], ignored: &[BBox], iou: f64) {
        let all: Vec<BBox> = reference.iter().chain(ignored).copied().collect();
        let pairs = match_pairs(detections, &all, iou);
        let on_ignored = pairs.iter().filter(|&&(_, j)| j >= reference.len()).count();
        self.matched += pairs.len() - on_ignored;
        self.detected += detections.len() - on_ignored;
        self.reference += reference.len();
    }
}

/// Number of one-to-one matches with IoU ≥ `iou`, taken greedily from the highest IoU down.
pub fn match_frame(detections: &[BBox], reference: &[BBox], iou: f64) -> usize {
    match_pairs(detections, reference, iou).len()
}

/// The one-to-one matches (detection index, reference index) with IoU ≥ `iou`, taken greedily
/// from the highest IoU down.
pub fn match_pairs(detections: &[BBox], reference: &[BBox], iou: f64) -> Vec<(usize, usize)> {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, d) in detections.iter().enumerate() {
        for (j, r) in reference.iter().enumerate() {
            let v = d.iou(r);
            if v >= iou {
                pairs.push((v, i, j));
            }
        }
    }
    pairs.sort_unstable_by(|a, b| b.0.total_cmp(&a.0));
    let (mut used_d, mut used_r) = (vec![false; detections.len()], vec![false; reference.len()]);
    let mut matched = Vec::new();
    for (_, i, j) in pairs {
        if !used_d[i] && !used_r[j] {
            used_d[i] = true;
            used_r[j] = true;
            matched.push((i, j));
        }
    }
    matched
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matching_is_one_to_one_at_the_iou_threshold() {
        let gt = [BBox::new(0.0, 0.0, 10.0, 10.0), BBox::new(100.0, 0.0, 10.0, 10.0)];
        // Two detections on the first box (only one may match), one at IoU 1/3 with the second.
        let det = [BBox::new(0.0, 0.0, 10.0, 10.0), BBox::new(1.0, 0.0, 10.0, 10.0), BBox::new(105.0, 0.0, 10.0, 10.0)];
        let mut c = MatchCounts::default();
        c.add_frame(&det, &gt, MATCH_IOU);
        assert_eq!(c, MatchCounts { matched: 1, detected: 3, reference: 2 });
        assert_eq!((c.recall(), c.precision()), (0.5, 1.0 / 3.0));
        assert!((c.f1() - 0.4).abs() < 1e-12);
        assert_eq!(MatchCounts::default().f1(), 1.0);
    }

    #[test]
    fn detections_on_ignored_boxes_are_not_counted() {
        let gt = [BBox::new(0.0, 0.0, 10.0, 10.0)];
        let ignored = [BBox::new(50.0, 0.0, 10.0, 10.0)];
        let det = [BBox::new(0.0, 0.0, 10.0, 10.0), BBox::new(50.0, 0.0, 10.0, 10.0), BBox::new(90.0, 0.0, 5.0, 5.0)];
        let mut c = MatchCounts::default();
        c.add_frame_with_ignored(&det, &gt, &ignored, MATCH_IOU);
        assert_eq!(c, MatchCounts { matched: 1, detected: 2, reference: 1 });
    }
}
