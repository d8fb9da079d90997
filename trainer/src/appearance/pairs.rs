//! Training pairs from tracklets, and the augmentation applied to each crop of a pair.
//!
//! - **Positive**: two different crops of one tracklet (the IOU tracker's links are reliable
//!   over short spans, so they are the same road user).
//! - **Negative**: one crop each of two tracklets of the same family and sequence that are
//!   *surely different*. Two tracklets whose frame spans overlap were seen at the same time
//!   (a road user is in one place at a time), so they are negatives; two tracklets whose spans are
//!   `gap ≥ negative_gap` frames apart are negatives too. Tracklets separated by a shorter gap
//!   are never paired: that is what a track broken by a short occlusion or a missed detection
//!   looks like (the same person in two tracklets), and a negative there would teach the network
//!   to separate a road user from itself. Overlapping pairs can be turned off
//!   ([`PairRule::co_occurring`]), leaving only the gap rule.
//!
//! Tracklets are weighted equally (not by their number of crops), so a long tracklet does not
//! dominate the batch; each batch holds as many positives as negatives.

use super::data::FamilyCrops;
use std::collections::BTreeMap;
use vibe_shared::rng::SplitMix64;

/// Default for [`PairRule::negative_gap`], in frames: 50 frames are 2 s at 25 fps (TUD) and 5 s
/// at 10 fps (the PETS video), longer than the occlusions and detector dropouts that break an IOU
/// tracker's tracks; a longer gap would leave short sequences (TUD-Campus: 71 frames) almost no
/// gap negatives.
pub const DEFAULT_NEGATIVE_GAP: u32 = 50;

/// Which tracklet pairs are negatives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PairRule {
    /// Two tracklets whose spans are at least this many frames apart (first frame of the later
    /// minus last frame of the earlier) are negatives.
    pub negative_gap: u32,
    /// Whether tracklets whose spans overlap (seen at the same time) are negatives too.
    pub co_occurring: bool,
}

impl Default for PairRule {
    fn default() -> Self {
        Self { negative_gap: DEFAULT_NEGATIVE_GAP, co_occurring: true }
    }
}

impl PairRule {
    /// Whether tracklets with these (first, last) frame spans may form a negative pair.
    pub fn is_negative(&self, a: (u32, u32), b: (u32, u32)) -> bool {
        let gap = i64::from(a.0.max(b.0)) - i64::from(a.1.min(b.1));
        if gap <= 0 {
            self.co_occurring
        } else {
            gap >= i64::from(self.negative_gap)
        }
    }
}

/// One tracklet's crops (indices into the family's crops) and frame span.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tracklet {
    /// The tracklet id.
    pub id: u32,
    /// Crop indices, in frame order.
    pub crops: Vec<usize>,
    /// First and last frame.
    pub span: (u32, u32),
}

/// The tracklets of a set of crops, by id.
pub fn tracklets(crops: &FamilyCrops) -> Vec<Tracklet> {
    let mut by_id: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (k, i) in crops.info.iter().enumerate() {
        by_id.entry(i.tracklet).or_default().push(k);
    }
    by_id
        .into_iter()
        .map(|(id, mut ks)| {
            ks.sort_by_key(|&k| crops.info[k].frame);
            let span = (crops.info[ks[0]].frame, crops.info[*ks.last().unwrap_or(&ks[0])].frame);
            Tracklet { id, crops: ks, span }
        })
        .collect()
}

/// A pair of crops (indices into the set `set` of the sampler's sets) and its label.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pair {
    /// Which crops set.
    pub set: usize,
    /// First crop.
    pub a: usize,
    /// Second crop.
    pub b: usize,
    /// Same road user.
    pub positive: bool,
}

/// Draws balanced batches of pairs from one or more crops sets (pairs never cross sets).
#[derive(Debug, Clone)]
pub struct PairSampler {
    /// Per set: tracklets with at least two crops (indices into `tracklets[set]`).
    positive_sources: Vec<(usize, usize)>,
    /// Per set, per tracklet: the tracklets it may form a negative with.
    partners: Vec<Vec<Vec<usize>>>,
    /// (set, tracklet) with at least one partner.
    negative_sources: Vec<(usize, usize)>,
    tracklets: Vec<Vec<Tracklet>>,
}

impl PairSampler {
    /// A sampler over `sets` (same family) with the negative rule `rule`.
    pub fn new(sets: &[&FamilyCrops], rule: PairRule) -> Self {
        let tracklets: Vec<Vec<Tracklet>> = sets.iter().map(|s| tracklets(s)).collect();
        let mut positive_sources = Vec::new();
        let mut negative_sources = Vec::new();
        let mut partners = Vec::new();
        for (s, ts) in tracklets.iter().enumerate() {
            let mut per = Vec::with_capacity(ts.len());
            for (i, t) in ts.iter().enumerate() {
                if t.crops.len() >= 2 {
                    positive_sources.push((s, i));
                }
                let p: Vec<usize> = (0..ts.len()).filter(|&j| j != i && rule.is_negative(t.span, ts[j].span)).collect();
                if !p.is_empty() {
                    negative_sources.push((s, i));
                }
                per.push(p);
            }
            partners.push(per);
        }
        Self { positive_sources, partners, negative_sources, tracklets }
    }

    /// Tracklets that can give a positive pair.
    pub fn positive_tracklets(&self) -> usize {
        self.positive_sources.len()
    }

    /// Tracklets that can give a negative pair.
    pub fn negative_tracklets(&self) -> usize {
        self.negative_sources.len()
    }

    /// Whether both kinds of pair can be drawn.
    pub fn can_sample(&self) -> bool {
        !self.positive_sources.is_empty() && !self.negative_sources.is_empty()
    }

    /// The tracklets of set `s`.
    pub fn tracklets(&self, s: usize) -> &[Tracklet] {
        &self.tracklets[s]
    }

    /// `n` positives then `n` negatives (an empty batch when [`can_sample`](Self::can_sample) is
    /// false).
    pub fn batch(&self, n: usize, rng: &mut SplitMix64) -> Vec<Pair> {
        let mut out = Vec::with_capacity(2 * n);
        if !self.can_sample() {
            return out;
        }
        for _ in 0..n {
            let (s, t) = self.positive_sources[rng.below(self.positive_sources.len())];
            let crops = &self.tracklets[s][t].crops;
            let two = rng.sample(crops.len(), 2);
            out.push(Pair { set: s, a: crops[two[0]], b: crops[two[1]], positive: true });
        }
        for _ in 0..n {
            let (s, t) = self.negative_sources[rng.below(self.negative_sources.len())];
            let p = &self.partners[s][t];
            let u = p[rng.below(p.len())];
            let ca = &self.tracklets[s][t].crops;
            let cb = &self.tracklets[s][u].crops;
            out.push(Pair { set: s, a: ca[rng.below(ca.len())], b: cb[rng.below(cb.len())], positive: false });
        }
        out
    }
}

/// The random changes made to a training crop; each crop of a pair draws its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Augment {
    /// Probability of a horizontal flip.
    pub flip: f64,
    /// Largest shift, as a fraction of the crop's height (vertical) and width (horizontal).
    pub shift: f64,
    /// Contrast factor range: `c ∈ [1/contrast, contrast]` around grey 128.
    pub contrast: f64,
    /// Brightness offset range in grey levels: `b ∈ [−brightness, brightness]`.
    pub brightness: f64,
    /// Probability of random erasing (Zhong et al. 2017): a rectangle of 2–40 % of the crop,
    /// aspect 0.3–3.3, filled with uniform noise, so no single region (a background patch) can
    /// carry the match alone.
    pub erase: f64,
}

impl Default for Augment {
    fn default() -> Self {
        Self { flip: 0.5, shift: 0.0625, contrast: 1.25, brightness: 20.0, erase: 0.0 }
    }
}

impl Augment {
    /// No change at all.
    pub const NONE: Augment = Augment { flip: 0.0, shift: 0.0, contrast: 1.0, brightness: 0.0, erase: 0.0 };

    /// Writes an augmented copy of `src` (`height × width × 3` HWC) into `dst`; pixels shifted in
    /// from outside are the crop fill grey (114).
    pub fn apply(&self, src: &[u8], dst: &mut [u8], height: usize, width: usize, rng: &mut SplitMix64) {
        let flip = rng.uniform() < self.flip;
        let max_dy = (self.shift * height as f64).round() as i64;
        let max_dx = (self.shift * width as f64).round() as i64;
        let dy = if max_dy > 0 { rng.below(2 * max_dy as usize + 1) as i64 - max_dy } else { 0 };
        let dx = if max_dx > 0 { rng.below(2 * max_dx as usize + 1) as i64 - max_dx } else { 0 };
        let c = if self.contrast > 1.0 { self.contrast.powf(rng.range(-1.0, 1.0)) } else { 1.0 };
        let b = if self.brightness > 0.0 { rng.range(-self.brightness, self.brightness) } else { 0.0 };
        let mut lut = [0u8; 256];
        for (v, l) in lut.iter_mut().enumerate() {
            *l = ((v as f64 - 128.0) * c + 128.0 + b).round().clamp(0.0, 255.0) as u8;
        }
        let (h, w) = (height as i64, width as i64);
        for y in 0..h {
            let sy = y - dy;
            for x in 0..w {
                let sx0 = x - dx;
                let sx = if flip { w - 1 - sx0 } else { sx0 };
                let o = ((y * w + x) * 3) as usize;
                if (0..h).contains(&sy) && (0..w).contains(&sx) {
                    let i = ((sy * w + sx) * 3) as usize;
                    for ch in 0..3 {
                        dst[o + ch] = lut[src[i + ch] as usize];
                    }
                } else {
                    dst[o..o + 3].copy_from_slice(&vibe_shared::formats::crops::FILL_BGR);
                }
            }
        }
        if self.erase > 0.0 && rng.uniform() < self.erase {
            let area = rng.range(0.02, 0.4) * (height * width) as f64;
            let aspect = rng.range(0.3f64.ln(), 3.3f64.ln()).exp();
            let eh = ((area * aspect).sqrt().round() as usize).clamp(1, height);
            let ew = ((area / aspect).sqrt().round() as usize).clamp(1, width);
            let (y0, x0) = (rng.below(height - eh + 1), rng.below(width - ew + 1));
            for y in y0..y0 + eh {
                for v in &mut dst[(y * width + x0) * 3..(y * width + x0 + ew) * 3] {
                    *v = (rng.next_u64() >> 56) as u8;
                }
            }
        }
    }
}
