//! Training (contrastive loss on cosine distance, Adam) and held-out verification.
//!
//! Loss of a pair with distance `d = 1 − cos` and label `y` (1: same road user):
//! `y·d² + (1 − y)·max(0, m − d)²`. Positives are pulled together; negatives are pushed until
//! they are `m` apart and then left alone, so the network spends its capacity on the negatives
//! that are still confusable. The default `m = 0.5` (60° apart) sits well beyond the tracker's
//! default gate (`max_cosine` 0.2), which leaves room between the two.

use super::baseline;
use super::data::FamilyCrops;
use super::net::{EmbedConfig, EmbedNet};
use super::pairs::{tracklets, Augment, Pair, PairRule, PairSampler};
use super::verification::{cosine_distance, roc, verify, Verification};
use anyhow::{bail, Result};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;
use tch::nn::OptimizerConfig;
use tch::{Kind, Tensor};
use vibe_shared::rng::SplitMix64;

/// Default contrastive margin on the cosine distance.
pub const DEFAULT_MARGIN: f64 = 0.5;
/// The false-match rate at which the threshold is reported.
pub const TARGET_FMR: f64 = 0.01;

/// Everything a training run needs besides the data.
#[derive(Debug, Clone)]
pub struct TrainConfig {
    /// Optimiser steps.
    pub steps: usize,
    /// Pairs per step (half positive, half negative; rounded up to even).
    pub batch: usize,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// Contrastive margin `m`.
    pub margin: f64,
    /// Seed of the weights, the pair sampling and the augmentation.
    pub seed: u64,
    /// Which tracklet pairs are negatives.
    pub rule: PairRule,
    /// The augmentation of each training crop.
    pub augment: Augment,
    /// Log the loss every this many steps.
    pub log_every: usize,
    /// Network sizes.
    pub net: EmbedConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            steps: 600,
            batch: 64,
            learning_rate: 1e-3,
            margin: DEFAULT_MARGIN,
            seed: 1,
            rule: PairRule::default(),
            augment: Augment::default(),
            log_every: 25,
            net: EmbedConfig::default(),
        }
    }
}

/// The loss over `log_every` steps.
#[derive(Debug, Clone, Serialize)]
pub struct StepLog {
    /// The step this line ends on (1-based).
    pub step: usize,
    /// Mean contrastive loss over the logged steps.
    pub loss: f64,
    /// Mean cosine distance of the positive pairs.
    pub positive_distance: f64,
    /// Mean cosine distance of the negative pairs.
    pub negative_distance: f64,
    /// Seconds since training began.
    pub elapsed_s: f64,
}

/// A trained network with its log.
#[derive(Debug)]
pub struct Trained {
    /// The trained network.
    pub net: EmbedNet,
    /// The network as initialised (the untrained baseline; same seed, same weights as `net`
    /// before the first step).
    pub untrained: EmbedNet,
    /// The loss log.
    pub log: Vec<StepLog>,
    /// Seconds of training.
    pub seconds: f64,
    /// Crops and tracklets trained on.
    pub crops: usize,
    /// Tracklets that gave positives.
    pub positive_tracklets: usize,
    /// Tracklets that gave negatives.
    pub negative_tracklets: usize,
}

/// The contrastive loss of distances `d` with labels `y` (1 same, 0 different), mean over pairs.
pub fn contrastive_loss(d: &Tensor, y: &Tensor, margin: f64) -> Tensor {
    let pos: Tensor = y * d.square();
    let neg: Tensor = (1.0 - y) * (-(d - margin)).relu().square();
    (pos + neg).mean(Kind::Float)
}

/// Trains one network on the crops of `sets` (one family; pairs never cross sets), calling
/// `progress` after every step.
pub fn train(
    sets: &[&FamilyCrops],
    cfg: &TrainConfig,
    mut progress: impl FnMut(usize, Option<&StepLog>),
) -> Result<Trained> {
    let Some(first) = sets.first() else { bail!("no crops to train on") };
    let (h, w) = (first.height, first.width);
    if let Some(s) = sets.iter().find(|s| s.height != h || s.width != w || s.family != first.family) {
        bail!(
            "{}: {} crops of {}×{} cannot train with {} crops of {}×{}",
            s.source,
            s.family,
            s.height,
            s.width,
            first.family,
            h,
            w
        );
    }
    let stride = cfg.net.stride() as usize;
    if h % stride != 0 || w % stride != 0 {
        bail!("crops of {h}×{w}: height and width must be multiples of {stride}");
    }
    if cfg.batch < 2 || cfg.steps == 0 {
        bail!("--batch must be at least 2 and --steps at least 1");
    }
    let sampler = PairSampler::new(sets, cfg.rule);
    if !sampler.can_sample() {
        bail!(
            "{} crops: {} tracklets give positives and {} give negatives; need both (more frames, or a smaller --negative-gap)",
            first.family,
            sampler.positive_tracklets(),
            sampler.negative_tracklets()
        );
    }
    let net = EmbedNet::new(&cfg.net, cfg.seed);
    let mut untrained = EmbedNet::new(&cfg.net, cfg.seed);
    untrained.copy_from(&net)?;
    let mut opt = tch::nn::Adam::default()
        .build(&net.vs, cfg.learning_rate)
        .map_err(|e| anyhow::anyhow!("creating the Adam optimiser: {e}"))?;
    let mut rng = SplitMix64::new(cfg.seed ^ 0x5eed_a99e_a7a0_0001);
    let half = cfg.batch.div_ceil(2);
    let per = h * w * 3;
    let mut buf = vec![0u8; 4 * half * per];
    let labels: Vec<f32> = (0..2 * half).map(|i| if i < half { 1.0 } else { 0.0 }).collect();
    let y = Tensor::from_slice(&labels);
    let started = Instant::now();
    let mut log = Vec::new();
    let (mut acc, mut acc_pos, mut acc_neg, mut acc_n) = (0.0, 0.0, 0.0, 0usize);
    for step in 1..=cfg.steps {
        let pairs = sampler.batch(half, &mut rng);
        fill_batch(sets, &pairs, &cfg.augment, h, w, &mut buf, &mut rng);
        let n = pairs.len() as i64;
        let x = Tensor::from_slice(&buf).view([2 * n, h as i64, w as i64, 3]);
        let e = net.forward(&x);
        let (ea, eb) = (e.narrow(0, 0, n), e.narrow(0, n, n));
        let d = 1.0 - (&ea * &eb).sum_dim_intlist([1i64].as_slice(), false, Kind::Float);
        let loss = contrastive_loss(&d, &y, cfg.margin);
        opt.backward_step(&loss);
        acc += loss.double_value(&[]);
        acc_pos += d.narrow(0, 0, half as i64).mean(Kind::Float).double_value(&[]);
        acc_neg += d.narrow(0, half as i64, half as i64).mean(Kind::Float).double_value(&[]);
        acc_n += 1;
        let line = if step % cfg.log_every.max(1) == 0 || step == cfg.steps {
            let k = acc_n as f64;
            let l = StepLog {
                step,
                loss: acc / k,
                positive_distance: acc_pos / k,
                negative_distance: acc_neg / k,
                elapsed_s: started.elapsed().as_secs_f64(),
            };
            (acc, acc_pos, acc_neg, acc_n) = (0.0, 0.0, 0.0, 0);
            log.push(l);
            log.last()
        } else {
            None
        };
        progress(step, line);
    }
    Ok(Trained {
        net,
        untrained,
        log,
        seconds: started.elapsed().as_secs_f64(),
        crops: sets.iter().map(|s| s.len()).sum(),
        positive_tracklets: sampler.positive_tracklets(),
        negative_tracklets: sampler.negative_tracklets(),
    })
}

/// Writes the batch's first crops (all `a`s) then second crops (all `b`s), each augmented.
fn fill_batch(
    sets: &[&FamilyCrops],
    pairs: &[Pair],
    augment: &Augment,
    h: usize,
    w: usize,
    buf: &mut [u8],
    rng: &mut SplitMix64,
) {
    let per = h * w * 3;
    let n = pairs.len();
    for (i, p) in pairs.iter().enumerate() {
        let s = sets[p.set];
        augment.apply(s.crop(p.a), &mut buf[i * per..(i + 1) * per], h, w, rng);
        augment.apply(s.crop(p.b), &mut buf[(n + i) * per..(n + i + 1) * per], h, w, rng);
    }
}

/// Which identities decide whether an evaluation pair is the same road user.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Labels {
    /// The `gt_id` column: same ground-truth identity = positive, different = negative; crops
    /// without one are left out.
    GtId,
    /// Tracklet ids: same tracklet = positive; different tracklets = negative only where the
    /// training rule ([`PairRule`]) would call them negative.
    Tracklet,
}

/// The evaluation pairs of `crops`, as (positive distances, negative distances) of `embedding`
/// (`[n, dim]` row-major, one row per crop).
pub fn pair_distances(
    crops: &FamilyCrops,
    labels: Labels,
    rule: PairRule,
    embedding: &[f32],
    dim: usize,
) -> (Vec<f32>, Vec<f32>) {
    let n = crops.len();
    let spans: std::collections::HashMap<u32, (u32, u32)> =
        tracklets(crops).into_iter().map(|t| (t.id, t.span)).collect();
    let label = |i: usize, j: usize| -> Option<bool> {
        let (a, b) = (crops.info[i], crops.info[j]);
        match labels {
            Labels::GtId => Some(a.gt_id? == b.gt_id?),
            Labels::Tracklet => {
                if a.tracklet == b.tracklet {
                    Some(true)
                } else if rule.is_negative(spans[&a.tracklet], spans[&b.tracklet]) {
                    Some(false)
                } else {
                    None
                }
            }
        }
    };
    let parts: Vec<(Vec<f32>, Vec<f32>)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let (mut p, mut q) = (Vec::new(), Vec::new());
            let ei = &embedding[i * dim..(i + 1) * dim];
            for j in i + 1..n {
                if let Some(same) = label(i, j) {
                    let d = cosine_distance(ei, &embedding[j * dim..(j + 1) * dim]);
                    if same {
                        p.push(d);
                    } else {
                        q.push(d);
                    }
                }
            }
            (p, q)
        })
        .collect();
    let mut pos = Vec::new();
    let mut neg = Vec::new();
    for (p, q) in parts {
        pos.extend(p);
        neg.extend(q);
    }
    (pos, neg)
}

/// The verification numbers of one embedding on one evaluation set, with its ROC curve.
#[derive(Debug, Clone, Serialize)]
pub struct Scored {
    /// AUC and the threshold at [`TARGET_FMR`] (absent without both kinds of pair).
    pub verification: Option<Verification>,
    /// ROC points (false-match rate, true-match rate), thinned to at most 400.
    #[serde(skip)]
    pub roc: Vec<(f64, f64)>,
}

/// One evaluation set scored with the trained network, the untrained one and the histogram.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// The crops directory.
    pub source: String,
    /// Which frames: `"held-out"` (after the split) or `"all"`.
    pub part: String,
    /// Frames evaluated (inclusive).
    pub frames: (u32, u32),
    /// The labels used.
    pub labels: Labels,
    /// Crops in the evaluation (after leaving out crops without labels and subsampling).
    pub crops: usize,
    /// Positive pairs.
    pub positives: usize,
    /// Negative pairs.
    pub negatives: usize,
    /// The trained network.
    pub trained: Scored,
    /// The same network before training.
    pub untrained: Scored,
    /// The colour-histogram baseline.
    pub histogram: Scored,
    /// The trained network's (positive, negative) pair distances, for pooling across sets.
    #[serde(skip)]
    pub trained_distances: (Vec<f32>, Vec<f32>),
}

fn score(pos: &[f32], neg: &[f32]) -> Scored {
    let curve = roc(pos, neg);
    let step = curve.len().div_ceil(400).max(1);
    let mut thin: Vec<(f64, f64)> = curve.iter().step_by(step).copied().collect();
    if let Some(&last) = curve.last() {
        if thin.last() != Some(&last) {
            thin.push(last);
        }
    }
    Scored { verification: verify(pos, neg, TARGET_FMR), roc: thin }
}

/// Scores `crops` (the crops of one evaluation set) with the trained and untrained networks and
/// the histogram. Labels are the `gt_id` column when any crop has one, else tracklets. At most
/// `max_crops` crops (a seeded random subset) are paired, all pairs among them.
pub fn evaluate(
    crops: &FamilyCrops,
    part: &str,
    trained: &Trained,
    rule: PairRule,
    max_crops: usize,
    seed: u64,
) -> Evaluation {
    let labels = if crops.has_gt() { Labels::GtId } else { Labels::Tracklet };
    let kept: Vec<usize> =
        (0..crops.len()).filter(|&k| labels == Labels::Tracklet || crops.info[k].gt_id.is_some()).collect();
    let mut kept = kept;
    if kept.len() > max_crops {
        let mut rng = SplitMix64::new(seed ^ 0xe7a1_0000_0000_0001);
        let mut pick = rng.sample(kept.len(), max_crops);
        pick.sort_unstable();
        kept = pick.into_iter().map(|i| kept[i]).collect();
    }
    let subset = crops.select(&kept);
    let (h, w) = (subset.height, subset.width);
    let frames = (
        subset.info.iter().map(|i| i.frame).min().unwrap_or(0),
        subset.info.iter().map(|i| i.frame).max().unwrap_or(0),
    );
    let dim = trained.net.config.embedding_dim as usize;
    let e_trained = trained.net.embed_bytes(&subset.pixels, h, w, 256);
    let e_untrained = trained.untrained.embed_bytes(&subset.pixels, h, w, 256);
    let e_hist = baseline::embed_bytes(&subset.pixels, h, w);
    let (tp, tn) = pair_distances(&subset, labels, rule, &e_trained, dim);
    let (up, un) = pair_distances(&subset, labels, rule, &e_untrained, dim);
    let (hp, hn) = pair_distances(&subset, labels, rule, &e_hist, baseline::DIM);
    Evaluation {
        source: crops.source.clone(),
        part: part.to_owned(),
        frames,
        labels,
        crops: subset.len(),
        positives: tp.len(),
        negatives: tn.len(),
        trained: score(&tp, &tn),
        untrained: score(&up, &un),
        histogram: score(&hp, &hn),
        trained_distances: (tp, tn),
    }
}
