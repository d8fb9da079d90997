//! Verification metrics over pairs: ROC AUC by the exact rank statistic, the ROC curve, and the
//! cosine-distance threshold at a given false-match rate.
//!
//! A pair is *accepted* as the same road user when its distance `d ≤ t` (the tracker's gate,
//! `max_cosine`). The false-match rate at `t` is the share of negative pairs accepted, the
//! true-match rate the share of positive pairs accepted.

use serde::Serialize;

/// Verification numbers of one embedding on one set of pairs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Verification {
    /// ROC AUC: the probability that a random positive pair is closer than a random negative
    /// one (ties count one half).
    pub auc: f64,
    /// The largest distance threshold whose false-match rate is at most `target_fmr`.
    pub threshold: f64,
    /// The false-match rate at `threshold`.
    pub fmr: f64,
    /// The true-match rate at `threshold`.
    pub tmr: f64,
    /// The false-match rate asked for.
    pub target_fmr: f64,
}

/// ROC AUC of distances (smaller = more alike) of positive and negative pairs by the
/// Mann–Whitney rank statistic with average ranks for ties. `None` without both kinds.
pub fn auc(positives: &[f32], negatives: &[f32]) -> Option<f64> {
    if positives.is_empty() || negatives.is_empty() {
        return None;
    }
    let mut all: Vec<(f32, bool)> =
        positives.iter().map(|&d| (d, true)).chain(negatives.iter().map(|&d| (d, false))).collect();
    // descending distance: rank 1 is the least alike, so positives should get high ranks
    all.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut rank_sum = 0.0f64;
    let mut i = 0;
    while i < all.len() {
        let mut j = i;
        while j + 1 < all.len() && all[j + 1].0 == all[i].0 {
            j += 1;
        }
        // ranks i+1..=j+1, averaged
        let avg = (i + j + 2) as f64 / 2.0;
        rank_sum += avg * all[i..=j].iter().filter(|p| p.1).count() as f64;
        i = j + 1;
    }
    let (np, nn) = (positives.len() as f64, negatives.len() as f64);
    Some((rank_sum - np * (np + 1.0) / 2.0) / (np * nn))
}

/// Every distinct distance `d` in increasing order with the counts of positive and negative
/// pairs at a distance ≤ `d` (what a threshold of `d` accepts).
fn sweep(positives: &[f32], negatives: &[f32]) -> Vec<(f32, usize, usize)> {
    let mut all: Vec<(f32, bool)> =
        positives.iter().map(|&d| (d, true)).chain(negatives.iter().map(|&d| (d, false))).collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = Vec::new();
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut i = 0;
    while i < all.len() {
        let d = all[i].0;
        while i < all.len() && all[i].0 == d {
            if all[i].1 {
                tp += 1;
            } else {
                fp += 1;
            }
            i += 1;
        }
        out.push((d, tp, fp));
    }
    out
}

/// The ROC curve as (false-match rate, true-match rate) at every distinct threshold, from (0, 0)
/// to (1, 1).
pub fn roc(positives: &[f32], negatives: &[f32]) -> Vec<(f64, f64)> {
    let (np, nn) = (positives.len().max(1) as f64, negatives.len().max(1) as f64);
    std::iter::once((0.0, 0.0))
        .chain(sweep(positives, negatives).into_iter().map(|(_, tp, fp)| (fp as f64 / nn, tp as f64 / np)))
        .collect()
}

/// The largest observed distance `t` with at most `target_fmr` of the negatives at `d ≤ t`,
/// with the rates there; below every distance (nothing accepted), `t` is the smallest distance
/// minus a hair and both rates are 0. `None` without both kinds of pair.
pub fn threshold_at(positives: &[f32], negatives: &[f32], target_fmr: f64) -> Option<(f64, f64, f64)> {
    if positives.is_empty() || negatives.is_empty() {
        return None;
    }
    let (np, nn) = (positives.len() as f64, negatives.len() as f64);
    let steps = sweep(positives, negatives);
    let mut best = (f64::from(steps[0].0) - 1e-6, 0.0, 0.0);
    for (d, tp, fp) in steps {
        let fmr = fp as f64 / nn;
        if fmr > target_fmr {
            break;
        }
        best = (f64::from(d), fmr, tp as f64 / np);
    }
    Some(best)
}

/// AUC and the threshold at `target_fmr` together.
pub fn verify(positives: &[f32], negatives: &[f32], target_fmr: f64) -> Option<Verification> {
    let auc = auc(positives, negatives)?;
    let (threshold, fmr, tmr) = threshold_at(positives, negatives, target_fmr)?;
    Some(Verification { auc, threshold, fmr, tmr, target_fmr })
}

/// The cosine distance `1 − a·b` of two unit vectors.
pub fn cosine_distance(a: &[f32], b: &[f32]) -> f32 {
    1.0 - a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>()
}
