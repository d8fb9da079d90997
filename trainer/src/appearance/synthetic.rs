//! Seeded synthetic crops with known identities, for tests and for checking the trainer without
//! video: each identity is a figure with an upper and a lower colour on a random background;
//! identities come in mirrored pairs (red over blue, blue over red), so a colour histogram cannot
//! tell a pair apart and only the layout can. Each identity is visible in every frame, its track
//! broken into tracklets by short gaps, as an IOU tracker breaks real tracks.

use super::data::{CropInfo, FamilyCrops};
use vibe_shared::formats::crops::CropFamily;
use vibe_shared::rng::SplitMix64;

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticSpec {
    /// Number of identities (rounded down to even: they come in mirrored pairs).
    pub identities: usize,
    /// Frames of the sequence.
    pub frames: u32,
    /// Crop height.
    pub height: usize,
    /// Crop width.
    pub width: usize,
    /// Shortest and longest tracklet, frames.
    pub tracklet_len: (u32, u32),
    /// Shortest and longest gap between two tracklets of one identity, frames.
    pub gap_len: (u32, u32),
    /// Per-pixel noise amplitude (grey levels).
    pub noise: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for SyntheticSpec {
    fn default() -> Self {
        Self {
            identities: 10,
            frames: 150,
            height: 32,
            width: 16,
            tracklet_len: (10, 30),
            gap_len: (1, 4),
            noise: 30.0,
            seed: 1,
        }
    }
}

const PALETTE: [[f64; 3]; 6] = [
    [40.0, 40.0, 200.0],   // red (BGR)
    [200.0, 60.0, 40.0],   // blue
    [40.0, 170.0, 40.0],   // green
    [30.0, 200.0, 220.0],  // yellow
    [190.0, 190.0, 190.0], // light grey
    [150.0, 40.0, 150.0],  // purple
];

/// The (upper, lower) palette colours of identity `i`: identities `2k` and `2k + 1` are mirrored.
pub fn colours(i: usize) -> (usize, usize) {
    let k = i / 2;
    let a = k % PALETTE.len();
    let b = (a + 1 + k / PALETTE.len()) % PALETTE.len();
    if i % 2 == 0 {
        (a, b)
    } else {
        (b, a)
    }
}

/// Generates the crops (family `person`; sizes from `spec`), labelled with tracklets and with
/// `gt_id` = identity.
pub fn generate(spec: &SyntheticSpec) -> FamilyCrops {
    let mut rng = SplitMix64::new(spec.seed);
    let ids = spec.identities / 2 * 2;
    let (h, w) = (spec.height, spec.width);
    let mut info = Vec::new();
    let mut pixels = Vec::new();
    let mut next_tracklet = 0u32;
    // per identity: which tracklet covers each frame (None in gaps)
    let mut cover: Vec<Vec<Option<u32>>> = Vec::with_capacity(ids);
    for _ in 0..ids {
        let mut frames = vec![None; spec.frames as usize + 1];
        let mut f = 1 + rng.below(spec.gap_len.1 as usize + 1) as u32;
        while f <= spec.frames {
            let len = spec.tracklet_len.0 + rng.below((spec.tracklet_len.1 - spec.tracklet_len.0 + 1) as usize) as u32;
            let t = next_tracklet;
            next_tracklet += 1;
            for g in f..(f + len).min(spec.frames + 1) {
                frames[g as usize] = Some(t);
            }
            f += len + spec.gap_len.0 + rng.below((spec.gap_len.1 - spec.gap_len.0 + 1) as usize) as u32;
        }
        cover.push(frames);
    }
    let mut crop = vec![0u8; h * w * 3];
    for frame in 1..=spec.frames {
        for (id, c) in cover.iter().enumerate() {
            let Some(tracklet) = c[frame as usize] else { continue };
            draw(&mut crop, h, w, colours(id), spec.noise, &mut rng);
            pixels.extend_from_slice(&crop);
            info.push(CropInfo { tracklet, frame, gt_id: Some(id as u32) });
        }
    }
    FamilyCrops {
        source: format!("synthetic(seed {})", spec.seed),
        family: CropFamily::Person,
        height: h,
        width: w,
        frames: spec.frames,
        pixels,
        info,
    }
}

fn draw(crop: &mut [u8], h: usize, w: usize, (up, low): (usize, usize), noise: f64, rng: &mut SplitMix64) {
    let bg = [rng.range(60.0, 160.0), rng.range(60.0, 160.0), rng.range(60.0, 160.0)];
    let light = rng.range(-25.0, 25.0);
    let body_w = (w as f64 * rng.range(0.45, 0.7)).round() as usize;
    let left = rng.below(w - body_w + 1);
    let top = rng.below(h / 8 + 1);
    let bottom = h - rng.below(h / 8 + 1);
    let split = (h as f64 * rng.range(0.42, 0.58)) as usize;
    for y in 0..h {
        for x in 0..w {
            let inside = y >= top && y < bottom && x >= left && x < left + body_w;
            let base = if !inside {
                bg
            } else if y < split {
                PALETTE[up]
            } else {
                PALETTE[low]
            };
            for ch in 0..3 {
                let v = base[ch] + light + rng.range(-noise, noise);
                crop[(y * w + x) * 3 + ch] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// Writes `crops` as a crops directory (as `vibe-edge crops` would), with made-up boxes; the
/// crops must have their family's size.
pub fn write_dir(crops: &FamilyCrops, dir: &std::path::Path, fps: f64) -> anyhow::Result<()> {
    use vibe_shared::formats::crops::{write_crops, CropFamilyEntry, CropRow, CropSet, CropsManifest, FORMAT, VERSION};
    let family = crops.family;
    let rows = crops
        .info
        .iter()
        .enumerate()
        .map(|(k, i)| CropRow {
            family,
            index: k as u32,
            tracklet: i.tracklet,
            frame: i.frame,
            class: None,
            bbox: vibe_shared::BBox::new(10.0, 20.0, 30.0, 60.0),
            score: 1.0,
            gt_id: i.gt_id,
        })
        .collect();
    let manifest = CropsManifest {
        format: FORMAT.into(),
        version: VERSION,
        video: format!("{} (synthetic)", crops.source),
        detections: "synthetic".into(),
        gt: crops.has_gt().then(|| "synthetic".into()),
        frames: crops.frames,
        fps,
        iou_tracker: Default::default(),
        families: vec![CropFamilyEntry {
            name: family.name().into(),
            height: crops.height,
            width: crops.width,
            count: crops.len(),
            file: family.default_file(),
        }],
    };
    let set = CropSet { manifest, rows, pixels: vec![(family, crops.pixels.clone())] };
    write_crops(dir, &set).map_err(|e| anyhow::anyhow!("writing synthetic crops to {}: {e}", dir.display()))
}
