//! The appearance model on the edge: cutting a detection's crop (one function, used by
//! `vibe-edge crops` to make the training data and by the runtime embedder, so training and use
//! see identical pixels) and running the per-family Siamese embedder through ONNX Runtime.
//!
//! The contract (issue 10): a `person` crop is 128 × 64 (H × W), a `vehicle` crop 64 × 128; the
//! detection box is widened or heightened about its centre to the family's aspect ratio W / H
//! (never shrunk), that rectangle of the BGR frame is resampled to W × H bilinearly (OpenCV
//! `INTER_LINEAR`), and what lies outside the image reads as (114, 114, 114). The embedder model
//! takes `crops`: uint8 `[batch, H, W, 3]` (exactly a crops file's bytes) and gives
//! `embedding`: float32 `[batch, D]`, unit length; its metadata names the family and sizes.

pub mod crops;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use opencv::core::{Mat, Scalar, Size, BORDER_CONSTANT, CV_64F, CV_8UC3};
use opencv::imgproc::{warp_affine, INTER_LINEAR, WARP_INVERSE_MAP};
use opencv::prelude::*;

use crate::source::FrameSource;
use crate::track::run::FeatureSource;
use vibe_shared::formats::crops::{CropFamily, FILL_BGR};
use vibe_shared::{BBox, Detection};

/// The metadata value `vibe.kind` of an appearance model.
pub const KIND: &str = "appearance";
/// The `vibe.format_version` this code runs.
pub const FORMAT_VERSION: &str = "1";
/// Name of the model's input.
pub const INPUT: &str = "crops";
/// Name of the model's output.
pub const OUTPUT: &str = "embedding";

/// The rectangle a box is cut as: the box widened or heightened about its centre to `family`'s
/// aspect ratio W / H (never shrunk). `(x, y, w, h)` in pixels.
pub fn crop_rect(bbox: &BBox, family: CropFamily) -> BBox {
    let aspect = family.aspect();
    let (cx, cy) = (bbox.x + 0.5 * bbox.w, bbox.y + 0.5 * bbox.h);
    let (w, h) = if bbox.w < aspect * bbox.h { (aspect * bbox.h, bbox.h) } else { (bbox.w, bbox.w / aspect) };
    BBox::new(cx - 0.5 * w, cy - 0.5 * h, w, h)
}

/// Cuts crops out of frames, reusing its OpenCV buffers (one transform matrix and one output
/// image per family), so that after the first crop of each family no call allocates.
pub struct CropCutter {
    transform: Mat,
    out: [Mat; 2],
}

impl CropCutter {
    /// A cutter with empty buffers.
    pub fn new() -> anyhow::Result<Self> {
        let transform = Mat::new_rows_cols_with_default(2, 3, CV_64F, Scalar::all(0.0))?;
        Ok(Self { transform, out: [Mat::default(), Mat::default()] })
    }

    /// Cut `bbox`'s crop of `family` out of the BGR frame into `out` (`family.crop_bytes()`
    /// bytes, H × W × 3, row-major HWC BGR) — see the [module](self) for the contract.
    ///
    /// The resampling is one `warpAffine` (bilinear, constant border 114) from the output pixel
    /// grid to the rectangle: output pixel `(i, j)` samples the frame at
    /// `x0 + (j + ½)·s − ½`, `y0 + (i + ½)·s − ½` with `s` = rectangle width / W, the same
    /// pixel-centre mapping as `cv::resize` with `INTER_LINEAR`, and pixels outside the frame are
    /// the fill grey (so a box partly outside the image needs no padded copy of the frame).
    pub fn cut(&mut self, frame: &Mat, bbox: &BBox, family: CropFamily, out: &mut [u8]) -> anyhow::Result<()> {
        if out.len() != family.crop_bytes() {
            anyhow::bail!("crop buffer has {} bytes, a {family} crop {}", out.len(), family.crop_bytes());
        }
        if frame.typ() != CV_8UC3 || frame.empty() {
            anyhow::bail!("frame must be a non-empty 8-bit BGR image (CV_8UC3), found type {}", frame.typ());
        }
        if ![bbox.x, bbox.y, bbox.w, bbox.h].iter().all(|v| v.is_finite()) || bbox.w <= 0.0 || bbox.h <= 0.0 {
            anyhow::bail!("box {bbox:?} is not finite with a positive size");
        }
        let r = crop_rect(bbox, family);
        let (ow, oh) = (family.width(), family.height());
        let s = r.w / ow as f64;
        let m = [[s, 0.0, r.x + 0.5 * s - 0.5], [0.0, r.h / oh as f64, r.y + 0.5 * (r.h / oh as f64) - 0.5]];
        for (i, row) in m.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                *self.transform.at_2d_mut::<f64>(i as i32, j as i32)? = *v;
            }
        }
        let fill = Scalar::new(f64::from(FILL_BGR[0]), f64::from(FILL_BGR[1]), f64::from(FILL_BGR[2]), 0.0);
        let dst = &mut self.out[family as usize];
        warp_affine(
            frame,
            dst,
            &self.transform,
            Size::new(ow as i32, oh as i32),
            INTER_LINEAR | WARP_INVERSE_MAP,
            BORDER_CONSTANT,
            fill,
        )?;
        let bytes = dst.data_bytes()?;
        if bytes.len() != out.len() {
            anyhow::bail!("OpenCV gave a crop of {} bytes, expected {}", bytes.len(), out.len());
        }
        out.copy_from_slice(bytes);
        Ok(())
    }
}

/// Cut one crop with a fresh [`CropCutter`] (tests, one-off use; a loop keeps a cutter).
pub fn cut_crop(frame: &Mat, bbox: &BBox, family: CropFamily, out: &mut [u8]) -> anyhow::Result<()> {
    CropCutter::new()?.cut(frame, bbox, family, out)
}

/// What an appearance model's file says about itself, checked against the contract.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    /// The model file.
    pub path: PathBuf,
    /// The class family it embeds.
    pub family: CropFamily,
    /// Length of an embedding.
    pub dim: usize,
    /// `vibe.trained_on`, if written.
    pub trained_on: Option<String>,
    /// `vibe.max_cosine`, the cosine-distance threshold at 1 % false matches measured by the
    /// trainer, if written (finite, in [0, 2]).
    pub max_cosine: Option<f32>,
}

/// One family's session with its reused batch buffers.
struct FamilyModel {
    info: ModelInfo,
    session: ort::session::Session,
    /// Crops of this frame's detections of the family, one after the other.
    batch: Vec<u8>,
    /// Which detection each crop is.
    members: Vec<usize>,
}

/// Time spent per part of [`Embedder::embed_timed`], summed over calls.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EmbedTimes {
    /// Cutting the crops.
    pub cut: Duration,
    /// ONNX Runtime `run` and copying the embeddings out.
    pub run: Duration,
}

/// Appearance embeddings of a frame's detections, one ONNX model per class family.
///
/// Every detection gets `dim()` floats. A detection of a family without a model gets zeros, which
/// the trackers read as "no feature": appearance neither matches nor vetoes it, and it is
/// associated by position and overlap alone.
pub struct Embedder {
    models: Vec<FamilyModel>,
    cutter: CropCutter,
    features: Vec<f32>,
    dim: usize,
}

impl Embedder {
    /// Load `path`: one model file, or a directory whose `*.onnx` files are appearance models
    /// (one per family, told apart by their metadata). `threads` ONNX Runtime intra-op threads
    /// per session; buffers are sized for `capacity` detections per frame (more grow them once).
    pub fn load(path: &Path, threads: usize, capacity: usize) -> anyhow::Result<Self> {
        let files = if path.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(path)
                .map_err(|e| anyhow::anyhow!("appearance models {}: {e}", path.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
                .collect();
            files.sort();
            if files.is_empty() {
                anyhow::bail!("appearance models {}: no .onnx file in the directory", path.display());
            }
            files
        } else {
            vec![path.to_path_buf()]
        };
        let mut models: Vec<FamilyModel> = Vec::new();
        for file in files {
            let session = crate::runtime::session_from_file(&file, threads.max(1))?;
            let info = check_model(&file, &session)?;
            if let Some(other) = models.iter().find(|m| m.info.family == info.family) {
                anyhow::bail!(
                    "appearance models {} and {} are both for the {} family (one per family)",
                    other.info.path.display(),
                    file.display(),
                    info.family
                );
            }
            if let Some(first) = models.first() {
                if first.info.dim != info.dim {
                    anyhow::bail!(
                        "appearance model {} gives {}-float embeddings but {} gives {} (the tracker needs one length)",
                        file.display(),
                        info.dim,
                        first.info.path.display(),
                        first.info.dim
                    );
                }
            }
            let n = capacity.max(1);
            models.push(FamilyModel {
                batch: Vec::with_capacity(n * info.family.crop_bytes()),
                members: Vec::with_capacity(n),
                info,
                session,
            });
        }
        let dim = models.first().map_or(0, |m| m.info.dim);
        Ok(Self { models, cutter: CropCutter::new()?, features: Vec::with_capacity(capacity.max(1) * dim), dim })
    }

    /// Length of an embedding (the tracker's `feature_dim`).
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The loaded models.
    pub fn models(&self) -> impl Iterator<Item = &ModelInfo> + '_ {
        self.models.iter().map(|m| &m.info)
    }

    /// The tracker's appearance threshold the models carry (`vibe.max_cosine`): the person
    /// model's when it has one, else the vehicle model's; with the model it came from.
    pub fn max_cosine(&self) -> Option<(f32, &ModelInfo)> {
        CropFamily::ALL.into_iter().find_map(|f| {
            let m = self.models.iter().find(|m| m.info.family == f)?;
            m.info.max_cosine.map(|c| (c, &m.info))
        })
    }

    /// Whether a model for `family` is loaded.
    pub fn has(&self, family: CropFamily) -> bool {
        self.models.iter().any(|m| m.info.family == family)
    }

    /// The embeddings of `detections` in the BGR `frame`: `dim()` floats per detection, in
    /// detection order. All crops of one family are cut into one buffer and run as one batch.
    pub fn embed(&mut self, frame: &Mat, detections: &[Detection]) -> anyhow::Result<&[f32]> {
        let mut times = EmbedTimes::default();
        self.embed_timed(frame, detections, &mut times)
    }

    /// [`embed`](Self::embed), adding the time of each part to `times`.
    pub fn embed_timed(
        &mut self,
        frame: &Mat,
        detections: &[Detection],
        times: &mut EmbedTimes,
    ) -> anyhow::Result<&[f32]> {
        let dim = self.dim;
        self.features.clear();
        // zero: "no feature" for the families without a model
        self.features.resize(detections.len() * dim, 0.0);
        for model in &mut self.models {
            let t0 = Instant::now();
            let family = model.info.family;
            let n_bytes = family.crop_bytes();
            model.members.clear();
            model.members.extend((0..detections.len()).filter(|&i| CropFamily::of(detections[i].class) == family));
            let n = model.members.len();
            if n == 0 {
                continue;
            }
            model.batch.resize(n * n_bytes, 0);
            for (k, &i) in model.members.iter().enumerate() {
                let out = &mut model.batch[k * n_bytes..(k + 1) * n_bytes];
                self.cutter.cut(frame, &detections[i].bbox, family, out)?;
            }
            let t1 = Instant::now();
            // A new TensorRef per run: cloning one deadlocks in ort rc.15 (NATIVE_DEPS.md).
            let shape = [n, family.height(), family.width(), 3];
            let input = ort::value::TensorRef::from_array_view((shape, model.batch.as_slice()))
                .map_err(|e| anyhow::anyhow!("crops tensor: {e}"))?;
            let path = &model.info.path;
            let outputs = model
                .session
                .run(ort::inputs![INPUT => input])
                .map_err(|e| anyhow::anyhow!("ONNX Runtime run on {}: {e}", path.display()))?;
            let (out_shape, values) = outputs[0]
                .try_extract_tensor::<f32>()
                .map_err(|e| anyhow::anyhow!("appearance model {}: output is not f32: {e}", path.display()))?;
            if out_shape.len() != 2 || out_shape[0] != n as i64 || out_shape[1] != dim as i64 {
                anyhow::bail!(
                    "appearance model {} gave an output of shape {:?} for {n} crops, expected [{n}, {dim}]",
                    path.display(),
                    out_shape.to_vec()
                );
            }
            for (k, &i) in model.members.iter().enumerate() {
                self.features[i * dim..(i + 1) * dim].copy_from_slice(&values[k * dim..(k + 1) * dim]);
            }
            times.cut += t1 - t0;
            times.run += t1.elapsed();
        }
        Ok(&self.features)
    }
}

/// The embeddings of each frame's detections, reading the video in step with the detections
/// (video frame `n` is MOT frame `n + 1`): a [`FeatureSource`] for
/// [`run_sequence_with_features`](crate::track::run::run_sequence_with_features).
pub struct VideoEmbeddings<S: FrameSource> {
    source: S,
    name: String,
    embedder: Embedder,
    frame: Mat,
    read: u32,
    times: EmbedTimes,
    embedded: u64,
}

impl<S: FrameSource> VideoEmbeddings<S> {
    /// Embed the detections of `source`'s frames (`name` for errors) with `embedder`.
    pub fn new(source: S, name: impl Into<String>, embedder: Embedder) -> Self {
        Self {
            source,
            name: name.into(),
            embedder,
            frame: Mat::default(),
            read: 0,
            times: EmbedTimes::default(),
            embedded: 0,
        }
    }

    /// Time spent cutting and running, summed over the frames embedded.
    pub fn times(&self) -> EmbedTimes {
        self.times
    }

    /// Frames whose detections were embedded.
    pub fn frames_embedded(&self) -> u64 {
        self.embedded
    }

    /// The embedder.
    pub fn embedder(&self) -> &Embedder {
        &self.embedder
    }
}

impl<S: FrameSource> FeatureSource for VideoEmbeddings<S> {
    fn features(&mut self, frame: u32, detections: &[Detection]) -> anyhow::Result<&[f32]> {
        while self.read < frame {
            match self.source.next_frame(&mut self.frame)? {
                Some(info) => self.read = u32::try_from(info.index + 1).unwrap_or(u32::MAX),
                None => anyhow::bail!(
                    "{}: the video ended after {} frames but the detections go on to frame {frame}",
                    self.name,
                    self.read
                ),
            }
        }
        if self.read != frame {
            anyhow::bail!("{}: frame {frame} is missing from the video (it jumped to {})", self.name, self.read);
        }
        self.embedded += 1;
        self.embedder.embed_timed(&self.frame, detections, &mut self.times)
    }
}

/// Check a loaded session against the contract: metadata `vibe.kind` = `appearance`,
/// `vibe.format_version` = 1, `vibe.family`, `vibe.input_height` / `vibe.input_width` equal to
/// the family's crop size, `vibe.embedding_dim`; input `crops` uint8 `[batch, H, W, 3]`; output
/// `embedding` float32 `[batch, D]`. Errors name the file.
pub fn check_model(path: &Path, session: &ort::session::Session) -> anyhow::Result<ModelInfo> {
    use ort::value::TensorElementType as T;
    let bad = |what: String| anyhow::anyhow!("appearance model {}: {what}", path.display());
    let meta = session.metadata().map_err(|e| bad(format!("cannot read its metadata: {e}")))?;
    let get = |key: &str| meta.custom(key);
    let need =
        |key: &str| get(key).ok_or_else(|| bad(format!("metadata `{key}` missing (not a vibe appearance model?)")));
    let kind = need("vibe.kind")?;
    if kind != KIND {
        return Err(bad(format!("metadata `vibe.kind` is {kind:?}, expected {KIND:?}")));
    }
    let version = need("vibe.format_version")?;
    if version != FORMAT_VERSION {
        return Err(bad(format!("metadata `vibe.format_version` is {version:?}, this edge runs {FORMAT_VERSION:?}")));
    }
    let name = need("vibe.family")?;
    let family = CropFamily::from_name(&name)
        .ok_or_else(|| bad(format!("metadata `vibe.family` is {name:?}, expected person or vehicle")))?;
    let number = |key: &str| -> anyhow::Result<usize> {
        let v = need(key)?;
        v.trim().parse::<usize>().map_err(|_| bad(format!("metadata `{key}` is {v:?}, not a whole number")))
    };
    let (h, w, dim) = (number("vibe.input_height")?, number("vibe.input_width")?, number("vibe.embedding_dim")?);
    if (h, w) != (family.height(), family.width()) {
        return Err(bad(format!(
            "metadata says {h}×{w} crops but {family} crops are {}×{} (H×W)",
            family.height(),
            family.width()
        )));
    }
    if dim == 0 {
        return Err(bad("metadata `vibe.embedding_dim` is 0".into()));
    }
    let [input] = session.inputs() else {
        return Err(bad(format!("has {} inputs, expected one (`{INPUT}`)", session.inputs().len())));
    };
    let in_shape: Vec<i64> = input.dtype().tensor_shape().map(|s| s.to_vec()).unwrap_or_default();
    let want_in = [-1, h as i64, w as i64, 3];
    let fits = |got: &[i64], want: &[i64]| {
        got.len() == want.len() && got.iter().zip(want).all(|(&g, &w)| w < 0 || g == w || g < 0)
    };
    if input.name() != INPUT || input.dtype().tensor_type() != Some(T::Uint8) || !fits(&in_shape, &want_in) {
        return Err(bad(format!(
            "input `{}` {:?} {in_shape:?}, expected `{INPUT}` uint8 [batch, {h}, {w}, 3]",
            input.name(),
            input.dtype().tensor_type()
        )));
    }
    let Some(output) = session.outputs().iter().find(|o| o.name() == OUTPUT) else {
        return Err(bad(format!("no output named `{OUTPUT}`")));
    };
    let out_shape: Vec<i64> = output.dtype().tensor_shape().map(|s| s.to_vec()).unwrap_or_default();
    if output.dtype().tensor_type() != Some(T::Float32) || !fits(&out_shape, &[-1, dim as i64]) {
        return Err(bad(format!(
            "output `{OUTPUT}` {:?} {out_shape:?}, expected float32 [batch, {dim}] (vibe.embedding_dim)",
            output.dtype().tensor_type()
        )));
    }
    if session.outputs().first().map(|o| o.name()) != Some(OUTPUT) {
        return Err(bad(format!("`{OUTPUT}` must be the first output")));
    }
    let max_cosine = match get("vibe.max_cosine") {
        None => None,
        Some(v) => match v.trim().parse::<f32>() {
            Ok(c) if c.is_finite() && (0.0..=2.0).contains(&c) => Some(c),
            _ => return Err(bad(format!("metadata `vibe.max_cosine` is {v:?}, not a number in [0, 2]"))),
        },
    };
    Ok(ModelInfo { path: path.to_path_buf(), family, dim, trained_on: get("vibe.trained_on"), max_cosine })
}

/// Build a small appearance model that follows the contract, for tests and benchmarks: the
/// normalised input `(x/255 − 0.5)/0.25` (NCHW) → GlobalAveragePool → `Gemm` with the fixed
/// `3 × dim` matrix `weights` (row-major, `dim` columns) → L2 normalisation. Returns the ONNX
/// bytes.
pub fn test_model(family: CropFamily, dim: usize, weights: &[f32]) -> anyhow::Result<Vec<u8>> {
    use vibe_shared::onnx::{Attr, Dim, ElemType, GraphBuilder};
    if weights.len() != 3 * dim {
        anyhow::bail!("weights have {} numbers, expected 3 × {dim}", weights.len());
    }
    let (h, w) = (family.height() as i64, family.width() as i64);
    let mut g = GraphBuilder::new("appearance_test");
    let x = g.input(INPUT, ElemType::U8, &[Dim::param("batch"), Dim::Fixed(h), Dim::Fixed(w), Dim::Fixed(3)]);
    let xf = g.fresh_name("xf");
    g.node("Cast", &[&x], &[&xf], [Attr::int("to", 1)]);
    let nchw = g.transpose(&xf, &[0, 3, 1, 2]);
    let c255 = g.initializer_f32("c255", &[], &[255.0]);
    let half = g.initializer_f32("half", &[], &[0.5]);
    let quarter = g.initializer_f32("quarter", &[], &[0.25]);
    let a = g.div(&nchw, &c255);
    let b = g.sub(&a, &half);
    let n = g.div(&b, &quarter);
    let pooled = g.global_average_pool(&n);
    let flat = g.flatten(&pooled, 1);
    let wt = g.initializer_f32("w", &[3, dim as i64], weights);
    let y = g.gemm(&flat, &wt, None, false);
    let e = g.lp_normalization(&y, 1, 2);
    g.rename(&e, OUTPUT);
    g.output(OUTPUT, ElemType::F32, &[Dim::param("batch"), Dim::Fixed(dim as i64)]);
    let (hs, ws, ds) = (h.to_string(), w.to_string(), dim.to_string());
    let model = g
        .build(
            17,
            "vibe-edge test",
            &[
                ("vibe.kind", KIND),
                ("vibe.family", family.name()),
                ("vibe.input_height", &hs),
                ("vibe.input_width", &ws),
                ("vibe.embedding_dim", &ds),
                ("vibe.format_version", FORMAT_VERSION),
                ("vibe.trained_on", "test"),
                ("vibe.seed", "0"),
            ],
        )
        .map_err(|e| anyhow::anyhow!("test appearance model: {e}"))?;
    Ok(model.to_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_rect_widens_or_heightens_never_shrinks() {
        // a 20×80 person box (narrower than 1:2) is widened to 40×80 about its centre
        let r = crop_rect(&BBox::new(10.0, 0.0, 20.0, 80.0), CropFamily::Person);
        assert_eq!((r.x, r.y, r.w, r.h), (0.0, 0.0, 40.0, 80.0));
        // a 60×80 person box (wider) is heightened to 60×120
        let r = crop_rect(&BBox::new(0.0, 20.0, 60.0, 80.0), CropFamily::Person);
        assert_eq!((r.x, r.y, r.w, r.h), (0.0, 0.0, 60.0, 120.0));
        // a vehicle box of 100×100 becomes 200×100
        let r = crop_rect(&BBox::new(50.0, 0.0, 100.0, 100.0), CropFamily::Vehicle);
        assert_eq!((r.x, r.y, r.w, r.h), (0.0, 0.0, 200.0, 100.0));
    }
}
