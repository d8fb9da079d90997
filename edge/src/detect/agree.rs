//! Agreement of a candidate detector (an int8 model) with a reference (its fp32 original): on
//! the same frames, candidate boxes are matched one-to-one to reference boxes of the same
//! road-user class at IoU ≥ 0.5; precision = matched / candidate boxes, recall = matched /
//! reference boxes, F1 their harmonic mean. Inference times of both are measured in the same
//! run, interleaved frame by frame (the order alternates), so a busy neighbour on a shared CPU
//! hits both alike and their ratio stays meaningful.

use std::time::Duration;

use vibe_shared::BBox;

use super::decode::Candidate;
use super::eval::{match_pairs, MatchCounts};
use super::quantize::{for_each_frame, FrameSelection};
use super::{Detector, StageTimes};
use crate::source::FrameSource;

/// Adds one frame's agreement: `candidate` boxes against `reference` boxes, class by class.
pub fn add_frame(counts: &mut MatchCounts, reference: &[Candidate], candidate: &[Candidate], iou: f64) {
    let mut classes: Vec<_> = reference.iter().chain(candidate).map(|c| c.class).collect();
    classes.sort_unstable_by_key(|c| c.code());
    classes.dedup();
    for class in classes {
        let of =
            |boxes: &[Candidate]| -> Vec<BBox> { boxes.iter().filter(|b| b.class == class).map(|b| b.bbox).collect() };
        let (r, c) = (of(reference), of(candidate));
        counts.matched += match_pairs(&c, &r, iou).len();
        counts.detected += c.len();
        counts.reference += r.len();
    }
}

/// Per-frame times of one model, in milliseconds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Timing {
    /// One sample per frame.
    pub samples_ms: Vec<f64>,
}

impl Timing {
    /// Adds one sample.
    pub fn push(&mut self, d: Duration) {
        self.samples_ms.push(d.as_secs_f64() * 1e3);
    }

    /// The median (0 without samples).
    pub fn median(&self) -> f64 {
        let mut s = self.samples_ms.clone();
        s.sort_unstable_by(f64::total_cmp);
        match s.len() {
            0 => 0.0,
            n if n % 2 == 1 => s[n / 2],
            n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
        }
    }

    /// The mean (0 without samples).
    pub fn mean(&self) -> f64 {
        if self.samples_ms.is_empty() {
            0.0
        } else {
            self.samples_ms.iter().sum::<f64>() / self.samples_ms.len() as f64
        }
    }

    /// The smallest sample (0 without samples).
    pub fn min(&self) -> f64 {
        self.samples_ms.iter().copied().reduce(f64::min).unwrap_or(0.0)
    }
}

/// What an agreement run measured.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Agreement {
    /// Frames compared.
    pub frames: usize,
    /// Candidate boxes matched to reference boxes (`detected` = candidate, `reference` = reference).
    pub counts: MatchCounts,
    /// Inference (`session.run`) time of the reference per frame.
    pub reference: Timing,
    /// Inference time of the candidate per frame.
    pub candidate: Timing,
}

impl Agreement {
    /// Candidate median inference time over the reference's (below 1: the candidate is faster).
    pub fn speed_ratio(&self) -> f64 {
        let r = self.reference.median();
        if r > 0.0 {
            self.candidate.median() / r
        } else {
            0.0
        }
    }
}

/// Runs `reference` and `candidate` on the selected frames of `source` and measures their
/// agreement and inference times. Before the first counted frame each model runs `warmup` times
/// on it (not counted). Frame by frame the order alternates (reference first on even frames).
pub fn agree_video(
    source: &mut impl FrameSource,
    reference: &mut Detector,
    candidate: &mut Detector,
    sel: &FrameSelection,
    warmup: usize,
    iou: f64,
) -> anyhow::Result<Agreement> {
    let mut out = Agreement::default();
    let (mut ref_boxes, mut cand_boxes): (Vec<Candidate>, Vec<Candidate>) = (Vec::new(), Vec::new());
    let mut first = true;
    let frames = for_each_frame(source, sel, |_, frame| {
        if first {
            for _ in 0..warmup {
                reference.detect(frame)?;
                candidate.detect(frame)?;
            }
            first = false;
        }
        let (mut tr, mut tc) = (StageTimes::default(), StageTimes::default());
        let mut run_reference = |boxes: &mut Vec<Candidate>| -> anyhow::Result<()> {
            boxes.clear();
            boxes.extend_from_slice(reference.detect_timed(frame, &mut tr)?);
            Ok(())
        };
        let mut run_candidate = |boxes: &mut Vec<Candidate>| -> anyhow::Result<()> {
            boxes.clear();
            boxes.extend_from_slice(candidate.detect_timed(frame, &mut tc)?);
            Ok(())
        };
        if out.frames % 2 == 0 {
            run_reference(&mut ref_boxes)?;
            run_candidate(&mut cand_boxes)?;
        } else {
            run_candidate(&mut cand_boxes)?;
            run_reference(&mut ref_boxes)?;
        }
        add_frame(&mut out.counts, &ref_boxes, &cand_boxes, iou);
        out.reference.push(tr.inference);
        out.candidate.push(tc.inference);
        out.frames += 1;
        Ok(())
    })?;
    if frames == 0 {
        anyhow::bail!("no frame in the selection (from frame {}, every {})", sel.start, sel.every.max(1));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vibe_shared::RoadUserClass;

    fn cand(x: f64, class: RoadUserClass) -> Candidate {
        Candidate { bbox: BBox::new(x, 0.0, 10.0, 10.0), score: 0.9, class, coco: 0 }
    }

    #[test]
    fn agreement_matches_boxes_of_the_same_class_only() {
        use RoadUserClass::*;
        let reference = [cand(0.0, Car), cand(100.0, Pedestrian), cand(200.0, Truck)];
        // Same car (shifted by 1 px: IoU 0.82); a truck where the reference has a pedestrian;
        // the reference truck missed; an extra box far away.
        let candidate = [cand(1.0, Car), cand(100.0, Truck), cand(400.0, Car)];
        let mut c = MatchCounts::default();
        add_frame(&mut c, &reference, &candidate, 0.5);
        assert_eq!(c, MatchCounts { matched: 1, detected: 3, reference: 3 });
        // Identical lists agree perfectly; a box shifted to IoU 1/3 does not match.
        let mut same = MatchCounts::default();
        add_frame(&mut same, &reference, &reference, 0.5);
        assert_eq!(same.f1(), 1.0);
        let mut shifted = MatchCounts::default();
        add_frame(&mut shifted, &[cand(0.0, Car)], &[cand(5.0, Car)], 0.5);
        assert_eq!((shifted.matched, shifted.f1()), (0, 0.0));
    }

    #[test]
    fn timing_statistics() {
        let mut t = Timing::default();
        assert_eq!((t.median(), t.mean(), t.min()), (0.0, 0.0, 0.0));
        for ms in [4, 1, 3, 2] {
            t.push(Duration::from_millis(ms));
        }
        assert!((t.median() - 2.5).abs() < 1e-9 && (t.mean() - 2.5).abs() < 1e-9 && (t.min() - 1.0).abs() < 1e-9);
        let a =
            Agreement { reference: t.clone(), candidate: Timing { samples_ms: vec![1.25] }, ..Agreement::default() };
        assert!((a.speed_ratio() - 0.5).abs() < 1e-9);
    }
}
