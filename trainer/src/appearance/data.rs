//! Crops of one family from one sequence, as the trainer uses them: the pixels and, per crop, its
//! tracklet, frame and ground-truth identity; read from a crops directory or built in memory.

use anyhow::{bail, Context, Result};
use std::path::Path;
use vibe_shared::formats::crops::{read_crops, CropFamily};

/// One crop's labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CropInfo {
    /// The IOU tracker's tracklet id (unique within its sequence).
    pub tracklet: u32,
    /// 1-based frame.
    pub frame: u32,
    /// The matched ground-truth identity, if any.
    pub gt_id: Option<u32>,
}

/// The crops of one family from one sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct FamilyCrops {
    /// Where they came from (the crops directory, or a test's name).
    pub source: String,
    /// The family.
    pub family: CropFamily,
    /// Crop height in pixels.
    pub height: usize,
    /// Crop width in pixels.
    pub width: usize,
    /// Frames of the sequence (the time split's scale).
    pub frames: u32,
    /// `len × height × width × 3` BGR bytes, crop `k` at `k · height · width · 3`.
    pub pixels: Vec<u8>,
    /// Labels of each crop, in pixel order.
    pub info: Vec<CropInfo>,
}

impl FamilyCrops {
    /// Bytes of one crop.
    pub fn crop_bytes(&self) -> usize {
        self.height * self.width * 3
    }

    /// Number of crops.
    pub fn len(&self) -> usize {
        self.info.len()
    }

    /// Whether there are no crops.
    pub fn is_empty(&self) -> bool {
        self.info.is_empty()
    }

    /// Crop `k`'s bytes.
    pub fn crop(&self, k: usize) -> &[u8] {
        let n = self.crop_bytes();
        &self.pixels[k * n..(k + 1) * n]
    }

    /// Whether any crop carries a ground-truth identity.
    pub fn has_gt(&self) -> bool {
        self.info.iter().any(|i| i.gt_id.is_some())
    }

    /// The crops whose frame passes `keep`, in order.
    pub fn filter_frames(&self, keep: impl Fn(u32) -> bool) -> FamilyCrops {
        let mut out = FamilyCrops { pixels: Vec::new(), info: Vec::new(), ..self.clone_empty() };
        for (k, i) in self.info.iter().enumerate() {
            if keep(i.frame) {
                out.pixels.extend_from_slice(self.crop(k));
                out.info.push(*i);
            }
        }
        out
    }

    /// A subset of the crops by index (in the given order).
    pub fn select(&self, indices: &[usize]) -> FamilyCrops {
        let mut out = FamilyCrops { pixels: Vec::new(), info: Vec::new(), ..self.clone_empty() };
        for &k in indices {
            out.pixels.extend_from_slice(self.crop(k));
            out.info.push(self.info[k]);
        }
        out
    }

    fn clone_empty(&self) -> FamilyCrops {
        FamilyCrops {
            source: self.source.clone(),
            family: self.family,
            height: self.height,
            width: self.width,
            frames: self.frames,
            pixels: Vec::new(),
            info: Vec::new(),
        }
    }

    /// Checks that pixels and labels agree in size and that frames are within `1..=frames`.
    pub fn check(&self) -> Result<()> {
        if self.height == 0 || self.width == 0 {
            bail!("{}: {} crops of size {}×{}", self.source, self.family, self.height, self.width);
        }
        if self.pixels.len() != self.info.len() * self.crop_bytes() {
            bail!(
                "{}: {} pixel bytes for {} {} crops of {}×{}×3",
                self.source,
                self.pixels.len(),
                self.info.len(),
                self.family,
                self.height,
                self.width
            );
        }
        if let Some(i) = self.info.iter().find(|i| i.frame == 0 || i.frame > self.frames) {
            bail!("{}: a crop at frame {} outside 1..={}", self.source, i.frame, self.frames);
        }
        Ok(())
    }

    /// The last frame of the training part when the last `holdout` of the frames is held out:
    /// frames `1..=cut` train, `cut+1..=frames` are held out.
    pub fn holdout_cut(&self, holdout: f64) -> u32 {
        ((f64::from(self.frames) * (1.0 - holdout)).floor() as u32).min(self.frames)
    }

    /// The time split: (frames `1..=cut`, frames after `cut`). A tracklet crossing the boundary
    /// is cut in two: each part keeps only its own side's crops.
    pub fn split(&self, holdout: f64) -> (FamilyCrops, FamilyCrops) {
        let cut = self.holdout_cut(holdout);
        (self.filter_frames(|f| f <= cut), self.filter_frames(|f| f > cut))
    }
}

/// Every family of a crops directory (families with no crops are absent), read and validated by
/// the shared reader.
pub fn read_dir(dir: &Path) -> Result<Vec<FamilyCrops>> {
    let set = read_crops(dir).with_context(|| format!("reading the crops directory {}", dir.display()))?;
    let mut out = Vec::new();
    for (family, pixels) in &set.pixels {
        let info: Vec<CropInfo> = set
            .family_rows(*family)
            .map(|r| CropInfo { tracklet: r.tracklet, frame: r.frame, gt_id: r.gt_id })
            .collect();
        if info.is_empty() {
            continue;
        }
        let crops = FamilyCrops {
            source: dir.display().to_string(),
            family: *family,
            height: family.height(),
            width: family.width(),
            frames: set.manifest.frames,
            pixels: pixels.clone(),
            info,
        };
        crops.check()?;
        out.push(crops);
    }
    Ok(out)
}
