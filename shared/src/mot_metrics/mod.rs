//! Multi-object tracking metrics: CLEAR-MOT, the identity metrics and HOTA, computed as the
//! reference tools compute them.
//!
//! - CLEAR-MOT (MOTA, MOTP, FP, FN, ID switches, fragmentations, MT/PT/ML) and the identity
//!   metrics (IDF1, IDP, IDR) reproduce py-motmetrics 1.4.0: the per-frame matching is its
//!   `MOTAccumulator` (keep last frame's pairs that are still close enough, then a minimum-cost
//!   assignment of the rest), the identity metrics its global min-cost matching of ids, and
//!   several sequences combine as its `compute_many(..., generate_overall=True)`.
//! - HOTA, DetA and AssA reproduce TrackEval: averaged over α = 0.05, 0.10, …, 0.95.
//!
//! One code path serves the image and the ground plane: [`evaluate`] takes a [`Matcher`] —
//! [`IouMatcher`] for boxes (distance 1 − IoU, as motmetrics), [`GroundMatcher`] for positions
//! in metres (Euclidean distance, as motmetrics' `"euc"`; HOTA similarity `1 − d / 2·max_dist`,
//! TrackEval's `zero_distance` 2 m at the default 1 m).
//!
//! MOTChallenge's conventions are options of the converters: [`boxes`] drops ground-truth rows
//! whose confidence is below `min_conf` (1 for MOT15), and [`IouMatcher::MOTCHALLENGE`]
//! matches at IoU ≥ 0.5.

pub mod assign;
mod clear;
mod hota;
mod identity;
mod summary;

#[cfg(test)]
mod tests;

pub use hota::{alpha, ALPHAS};
pub use summary::{render_json, render_table, Counts, HotaCounts, Metrics};

use crate::formats::mot::MotRow;
use crate::formats::trajectory::TrajectoryTable;
use crate::{BBox, GroundPoint};
use std::collections::{BTreeMap, HashMap, HashSet};

/// Why a sequence could not be scored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// The same id appears twice in one frame.
    #[error("{side}: id {id} appears more than once in frame {frame}")]
    DuplicateId {
        /// "ground truth" or "tracks".
        side: &'static str,
        /// The frame.
        frame: u32,
        /// The repeated id.
        id: i64,
    },
    /// A matching threshold outside its range.
    #[error("{0}")]
    Threshold(String),
    /// A box or point with a coordinate that is NaN or infinite.
    #[error("{side}: id {id} in frame {frame} has a coordinate that is not a finite number")]
    NonFinite {
        /// "ground truth" or "tracks".
        side: &'static str,
        /// The frame.
        frame: u32,
        /// The id.
        id: i64,
    },
    /// The assignment solver refused its input (cannot happen with finite costs).
    #[error("assignment: {0}")]
    Assignment(String),
}

/// One object in one frame: a ground-truth object or a tracker's hypothesis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation<T> {
    /// The frame number.
    pub frame: u32,
    /// The object's (ground truth) or track's (tracker) identity.
    pub id: i64,
    /// Where it is: a box in pixels or a ground point in metres.
    pub object: T,
}

/// How a ground-truth object and a hypothesis are compared; the one thing that differs between
/// image-space and ground-plane scoring.
pub trait Matcher {
    /// What is compared: a box, a ground point.
    type Object;

    /// The CLEAR-MOT distance (averaged into MOTP), or `None` where the pair may not match.
    fn distance(&self, gt: &Self::Object, hypothesis: &Self::Object) -> Option<f64>;

    /// HOTA's similarity in [0, 1]: 1 for a perfect match.
    fn similarity(&self, gt: &Self::Object, hypothesis: &Self::Object) -> f64;

    /// Whether an object can be compared at all (every coordinate finite).
    fn is_valid(&self, object: &Self::Object) -> bool;
}

/// Boxes match when their IoU is at least `min_iou`; the distance is 1 − IoU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IouMatcher {
    min_iou: f64,
}

impl IouMatcher {
    /// MOTChallenge's rule: a match needs IoU ≥ 0.5.
    pub const MOTCHALLENGE: Self = Self { min_iou: 0.5 };

    /// Match at IoU ≥ `min_iou`, which must lie in (0, 1].
    pub fn new(min_iou: f64) -> Result<Self, MetricsError> {
        if min_iou > 0.0 && min_iou <= 1.0 {
            Ok(Self { min_iou })
        } else {
            Err(MetricsError::Threshold(format!("IoU threshold {min_iou} is not in (0, 1]")))
        }
    }

    /// The smallest IoU that matches.
    pub fn min_iou(&self) -> f64 {
        self.min_iou
    }
}

impl Matcher for IouMatcher {
    type Object = BBox;

    fn distance(&self, gt: &BBox, hypothesis: &BBox) -> Option<f64> {
        // as motmetrics' iou_matrix: do not pair where 1 − IoU > the largest distance
        let d = 1.0 - gt.iou(hypothesis);
        (d <= 1.0 - self.min_iou).then_some(d)
    }

    fn similarity(&self, gt: &BBox, hypothesis: &BBox) -> f64 {
        gt.iou(hypothesis)
    }

    fn is_valid(&self, b: &BBox) -> bool {
        [b.x, b.y, b.w, b.h].iter().all(|v| v.is_finite())
    }
}

/// Ground points match when they are at most `max_dist` metres apart; the distance is in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundMatcher {
    max_dist: f64,
}

impl GroundMatcher {
    /// Match within `max_dist` metres (finite, > 0).
    pub fn new(max_dist: f64) -> Result<Self, MetricsError> {
        if max_dist > 0.0 && max_dist.is_finite() {
            Ok(Self { max_dist })
        } else {
            Err(MetricsError::Threshold(format!("distance threshold {max_dist} m is not a positive number")))
        }
    }

    /// The largest distance that matches, in metres.
    pub fn max_dist(&self) -> f64 {
        self.max_dist
    }

    fn squared(gt: &GroundPoint, hypothesis: &GroundPoint) -> f64 {
        (gt.x - hypothesis.x).powi(2) + (gt.y - hypothesis.y).powi(2)
    }
}

impl Matcher for GroundMatcher {
    type Object = GroundPoint;

    fn distance(&self, gt: &GroundPoint, hypothesis: &GroundPoint) -> Option<f64> {
        // as motmetrics' "euc": sqrt of the squared distance, do not pair where it exceeds max²
        let d2 = Self::squared(gt, hypothesis);
        (d2 <= self.max_dist * self.max_dist).then(|| d2.sqrt())
    }

    fn similarity(&self, gt: &GroundPoint, hypothesis: &GroundPoint) -> f64 {
        // TrackEval's euclidean similarity with zero_distance = 2·max_dist, so that α = 0.5
        // is the CLEAR threshold
        (1.0 - Self::squared(gt, hypothesis).sqrt() / (2.0 * self.max_dist)).max(0.0)
    }

    fn is_valid(&self, p: &GroundPoint) -> bool {
        p.x.is_finite() && p.y.is_finite()
    }
}

/// Scores one sequence: the tracker's hypotheses against the ground truth, frame by frame in
/// increasing frame order (a frame counts when either side has a row in it). Within a frame, rows
/// keep their order (it decides ties, as in motmetrics). Combine sequences with [`Counts::merge`]
/// and turn counts into rates with [`Metrics::from_counts`].
pub fn evaluate<M: Matcher>(
    matcher: &M,
    gt: &[Observation<M::Object>],
    hypotheses: &[Observation<M::Object>],
) -> Result<Counts, MetricsError> {
    for (side, rows) in [("ground truth", gt), ("tracks", hypotheses)] {
        if let Some(bad) = rows.iter().find(|r| !matcher.is_valid(&r.object)) {
            return Err(MetricsError::NonFinite { side, frame: bad.frame, id: bad.id });
        }
    }
    let seq = Indexed::new(gt, hypotheses)?;
    let mut clear = clear::Accumulator::new(seq.gt_ids, seq.hyp_ids);
    let mut ids = identity::Accumulator::default();
    let mut hota = hota::Accumulator::new(seq.gt_ids, seq.hyp_ids);
    for frame in &seq.frames {
        let (g, h) = (frame.gt_ids(), frame.hyp_ids());
        let distances = frame.matrix(|a, b| matcher.distance(&gt[a].object, &hypotheses[b].object));
        clear.update(&g, &h, &distances)?;
        ids.update(&g, &h, &distances);
        let similarity = frame.matrix(|a, b| matcher.similarity(&gt[a].object, &hypotheses[b].object));
        hota.add_alignment(&g, &h, &similarity);
    }
    let mut hota = hota.into_scoring();
    for frame in &seq.frames {
        let similarity = frame.matrix(|a, b| matcher.similarity(&gt[a].object, &hypotheses[b].object));
        hota.score_frame(&frame.gt_ids(), &frame.hyp_ids(), &similarity)?;
    }
    let mut counts = clear.finish();
    counts.num_frames = seq.frames.len();
    counts.idtp = ids.finish()?;
    counts.hota = hota.finish();
    Ok(counts)
}

/// Box observations of MOTChallenge rows, without the rows whose score (the ground truth's
/// "consider" flag) is below `min_conf` — `Some(1.0)` for MOTChallenge ground truth.
pub fn boxes(rows: &[MotRow], min_conf: Option<f64>) -> Vec<Observation<BBox>> {
    kept(rows, min_conf).map(|r| Observation { frame: r.frame, id: r.id, object: r.bbox }).collect()
}

/// Ground-point observations of MOTChallenge rows whose columns 8–9 hold the position in metres
/// (MOT15's PETS09-S2L1 and TUD-Stadtmitte ground truth), filtered by `min_conf` as [`boxes`].
pub fn ground_points(rows: &[MotRow], min_conf: Option<f64>) -> Vec<Observation<GroundPoint>> {
    kept(rows, min_conf)
        .map(|r| Observation { frame: r.frame, id: r.id, object: GroundPoint::new(r.extra[0], r.extra[1]) })
        .collect()
}

/// Ground-point observations of a trajectory table (`frame_id`, `track_id`, `x`, `y`).
pub fn trajectory_points(table: &TrajectoryTable) -> Vec<Observation<GroundPoint>> {
    table
        .points()
        .map(|p| Observation { frame: p.frame_id, id: i64::from(p.track_id), object: GroundPoint::new(p.x, p.y) })
        .collect()
}

fn kept(rows: &[MotRow], min_conf: Option<f64>) -> impl Iterator<Item = &MotRow> {
    // motmetrics keeps rows with Confidence >= min_confidence
    rows.iter().filter(move |r| min_conf.is_none_or(|m| r.score >= m))
}

/// A sequence grouped by frame, with ids mapped to dense indices.
struct Indexed {
    frames: Vec<Frame>,
    gt_ids: usize,
    hyp_ids: usize,
}

/// One frame: `(dense id, row index)` of its ground truth and hypotheses, in input order.
#[derive(Default)]
struct Frame {
    gt: Vec<(usize, usize)>,
    hyp: Vec<(usize, usize)>,
}

impl Indexed {
    fn new<T>(gt: &[Observation<T>], hyp: &[Observation<T>]) -> Result<Self, MetricsError> {
        let mut frames: BTreeMap<u32, Frame> = BTreeMap::new();
        let gt_ids = Self::group(gt, "ground truth", &mut frames, |f| &mut f.gt)?;
        let hyp_ids = Self::group(hyp, "tracks", &mut frames, |f| &mut f.hyp)?;
        Ok(Self { frames: frames.into_values().collect(), gt_ids, hyp_ids })
    }

    /// Adds one side's rows to their frames; returns how many distinct ids it has.
    fn group<T>(
        rows: &[Observation<T>],
        side: &'static str,
        frames: &mut BTreeMap<u32, Frame>,
        slot: impl Fn(&mut Frame) -> &mut Vec<(usize, usize)>,
    ) -> Result<usize, MetricsError> {
        let mut dense: HashMap<i64, usize> = HashMap::new();
        let mut seen = HashSet::new();
        for (index, row) in rows.iter().enumerate() {
            if !seen.insert((row.frame, row.id)) {
                return Err(MetricsError::DuplicateId { side, frame: row.frame, id: row.id });
            }
            let next = dense.len();
            let id = *dense.entry(row.id).or_insert(next);
            slot(frames.entry(row.frame).or_default()).push((id, index));
        }
        Ok(dense.len())
    }
}

impl Frame {
    fn gt_ids(&self) -> Vec<usize> {
        self.gt.iter().map(|&(id, _)| id).collect()
    }

    fn hyp_ids(&self) -> Vec<usize> {
        self.hyp.iter().map(|&(id, _)| id).collect()
    }

    /// The row-major `gt × hypotheses` matrix of `f(gt row, hypothesis row)`.
    fn matrix<V>(&self, f: impl Fn(usize, usize) -> V) -> Vec<V> {
        self.gt.iter().flat_map(|&(_, a)| self.hyp.iter().map(move |&(_, b)| (a, b))).map(|(a, b)| f(a, b)).collect()
    }
}
