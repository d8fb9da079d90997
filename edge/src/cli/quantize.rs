//! The command-line side of `vibe-edge quantize` and `vibe-edge agree` (their arguments and
//! what they print), kept beside the library code they call so `main.rs` only dispatches.

use std::path::{Path, PathBuf};

use crate::detect::agree::{agree_video, Agreement};
use crate::detect::eval::MATCH_IOU;
use crate::detect::quantize::{self, FrameSelection};
use crate::detect::{Detector, DetectorConfig, ModelKind, OptLevel, ScoreThresholds, SessionOptions};

/// The model families on the command line.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum KindArg {
    /// YOLOX (416×416 letterbox, BGR 0–255).
    Yolox,
    /// FastestDet (352×352 resize, BGR / 255).
    Fastestdet,
}

impl From<KindArg> for ModelKind {
    fn from(k: KindArg) -> Self {
        match k {
            KindArg::Yolox => ModelKind::Yolox,
            KindArg::Fastestdet => ModelKind::FastestDet,
        }
    }
}

/// Frame resampling on the command line.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResampleArg {
    /// Bilinear (the default of both kinds).
    Linear,
    /// Pixel-area averaging (FastestDet's own demo; slower, less aliasing when shrinking).
    Area,
}

impl From<ResampleArg> for crate::detect::Resample {
    fn from(r: ResampleArg) -> Self {
        match r {
            ResampleArg::Linear => crate::detect::Resample::Linear,
            ResampleArg::Area => crate::detect::Resample::Area,
        }
    }
}

/// ONNX Runtime graph optimisation levels on the command line.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum OptArg {
    /// No graph rewrites.
    Disable,
    /// Constant folding and redundant-node removal.
    Basic,
    /// Also node fusions (QDQ → QLinear operators).
    Extended,
    /// Also layout rewrites (the default).
    All,
}

impl From<OptArg> for OptLevel {
    fn from(o: OptArg) -> Self {
        match o {
            OptArg::Disable => OptLevel::Disable,
            OptArg::Basic => OptLevel::Basic,
            OptArg::Extended => OptLevel::Extended,
            OptArg::All => OptLevel::All,
        }
    }
}

fn parse_entry(s: &str) -> Result<(String, String), String> {
    let (k, v) =
        s.split_once('=').ok_or_else(|| format!("`{s}`: expected KEY=VALUE, e.g. session.qdqisint8allowed=1"))?;
    if k.trim().is_empty() {
        return Err(format!("`{s}`: the key is empty"));
    }
    Ok((k.trim().to_string(), v.trim().to_string()))
}

/// How the candidate (int8) model is run and compared; shared by `quantize` and `agree`.
#[derive(clap::Args, Debug, Clone)]
pub struct CompareArgs {
    /// Model family of both files.
    #[arg(long, value_enum, default_value_t = KindArg::Yolox)]
    pub kind: KindArg,
    /// ONNX Runtime intra-op threads of both sessions.
    #[arg(long, value_name = "N", default_value_t = crate::detect::DEFAULT_THREADS)]
    pub threads: usize,
    /// Minimum score of the boxes compared (every class).
    #[arg(long, value_name = "T", default_value_t = 0.3)]
    pub score: f32,
    /// Graph optimisation level of the candidate's session.
    #[arg(long, value_enum, default_value_t = OptArg::All)]
    pub opt_level: OptArg,
    /// Extra ONNX Runtime session entry for the candidate (repeatable), e.g.
    /// `--session-config session.qdqisint8allowed=1`.
    #[arg(long, value_name = "KEY=VALUE", value_parser = parse_entry)]
    pub session_config: Vec<(String, String)>,
    /// Untimed runs of each model on the first frame before measuring.
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub warmup: usize,
    /// Print one Markdown table row (frames, F1, precision, recall, ms, ratio) on stdout.
    #[arg(long)]
    pub markdown: bool,
}

/// Arguments of `vibe-edge agree`.
#[derive(clap::Args, Debug)]
pub struct AgreeArgs {
    /// Video whose frames both models see.
    #[arg(long, value_name = "V")]
    pub video: PathBuf,
    /// The reference model (the fp32 original).
    #[arg(long, value_name = "fp32.onnx")]
    pub reference: PathBuf,
    /// The model compared with it (an int8 quantisation).
    #[arg(long, value_name = "int8.onnx")]
    pub candidate: PathBuf,
    /// Frames compared.
    #[arg(long, value_name = "N", default_value_t = 100)]
    pub frames: usize,
    /// First frame compared (0-based).
    #[arg(long, value_name = "I", default_value_t = 0)]
    pub start: u64,
    /// Compare every K-th frame from --start.
    #[arg(long, value_name = "K", default_value_t = 1)]
    pub every: u64,
    /// Exit with status 1 when F1 is below this.
    #[arg(long, value_name = "F1")]
    pub min_f1: Option<f64>,
    #[command(flatten)]
    pub compare: CompareArgs,
}

/// Arguments of `vibe-edge quantize`.
#[derive(clap::Args, Debug)]
pub struct QuantizeArgs {
    /// Video whose frames calibrate the int8 model (the camera's own footage).
    #[arg(long, value_name = "V")]
    pub video: PathBuf,
    /// The fp32 model (default: the kind's default file from the model folders).
    #[arg(long, value_name = "fp32.onnx")]
    pub model: Option<PathBuf>,
    /// Where to write the int8 model.
    #[arg(long, value_name = "int8.onnx")]
    pub out: PathBuf,
    /// Quantisation recipe (`.deps/venv/bin/python scripts/python/quantize.py --list-recipes`).
    #[arg(long, value_name = "NAME", default_value = quantize::DEFAULT_RECIPE)]
    pub recipe: String,
    /// The weights' type: `auto` = s8 on a CPU with VNNI, u8 without (ONNX Runtime's u8 × s8
    /// kernels can saturate there; u8 weights run on its U8U8 kernels, which cannot); `s8`;
    /// `s8-7bit` (reduce_range); `u8`. A recipe that names it wins.
    #[arg(long, value_name = "W", default_value = "auto", value_parser = ["auto", "s8", "s8-7bit", "u8"])]
    pub weights: String,
    /// Calibration frames.
    #[arg(long, value_name = "N", default_value_t = 64)]
    pub frames: usize,
    /// First calibration frame (0-based).
    #[arg(long, value_name = "I", default_value_t = 0)]
    pub start: u64,
    /// Take every K-th frame from --start for calibration.
    #[arg(long, value_name = "K", default_value_t = 3)]
    pub every: u64,
    /// Keep the calibration tensors (NumPy .npy) at this path (default: removed afterwards).
    #[arg(long, value_name = "calib.npy")]
    pub keep_calib: Option<PathBuf>,
    /// Video for the agreement check (default: --video, on frames after the calibration frames).
    #[arg(long, value_name = "V")]
    pub agree_video: Option<PathBuf>,
    /// Frames of the agreement check (0: skip the check).
    #[arg(long, value_name = "N", default_value_t = 100)]
    pub agree_frames: usize,
    /// Exit with status 1 (the int8 file is kept) when the agreement F1 is below this.
    #[arg(long, value_name = "F1", default_value_t = 0.97)]
    pub min_f1: f64,
    #[command(flatten)]
    pub compare: CompareArgs,
}

fn detector(model: &Path, c: &CompareArgs, session: SessionOptions) -> anyhow::Result<Detector> {
    if !(0.0..=1.0).contains(&c.score) {
        anyhow::bail!("--score {} must be in [0, 1]", c.score);
    }
    Detector::new(&DetectorConfig {
        kind: c.kind.into(),
        model: Some(model.to_path_buf()),
        thresholds: ScoreThresholds::uniform(c.score),
        threads: c.threads.max(1),
        session,
        ..DetectorConfig::default()
    })
}

/// Runs the agreement check and prints its summary (and a Markdown row with `--markdown`).
fn check(
    video: &Path,
    reference: &Path,
    candidate: &Path,
    sel: &FrameSelection,
    c: &CompareArgs,
) -> anyhow::Result<Agreement> {
    let mut r = detector(reference, c, SessionOptions::default())?;
    let options = SessionOptions { opt_level: c.opt_level.into(), config: c.session_config.clone() };
    let mut k = detector(candidate, c, options)?;
    let mut source = crate::source::VideoSource::open(video)?;
    let a = agree_video(&mut source, &mut r, &mut k, sel, c.warmup, MATCH_IOU)?;
    let m = a.counts;
    eprintln!(
        "agreement of {} with {} on {} frames of {} (from frame {}, every {}; score ≥ {}, IoU ≥ {MATCH_IOU}, same class): F1 {:.3}, precision {:.3}, recall {:.3} ({} matched, {} candidate boxes, {} reference boxes)",
        candidate.display(),
        reference.display(),
        a.frames,
        video.display(),
        sel.start,
        sel.every.max(1),
        c.score,
        m.f1(),
        m.precision(),
        m.recall(),
        m.matched,
        m.detected,
        m.reference
    );
    eprintln!(
        "inference per frame, {} thread(s), interleaved: reference median {:.2} ms (mean {:.2}, best {:.2}), candidate median {:.2} ms (mean {:.2}, best {:.2}); candidate / reference = {:.2}",
        c.threads.max(1),
        a.reference.median(),
        a.reference.mean(),
        a.reference.min(),
        a.candidate.median(),
        a.candidate.mean(),
        a.candidate.min(),
        a.speed_ratio()
    );
    if c.markdown {
        vibe_shared::outln!(
            "| {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.3} | {:.3} | {:.3} |",
            candidate.file_name().map_or_else(String::new, |f| f.to_string_lossy().into_owned()),
            c.threads.max(1),
            a.frames,
            a.reference.median(),
            a.candidate.median(),
            a.speed_ratio(),
            m.f1(),
            m.precision(),
            m.recall()
        )?;
    }
    Ok(a)
}

/// `vibe-edge agree`.
pub fn agree(args: &AgreeArgs) -> anyhow::Result<()> {
    let sel = FrameSelection { start: args.start, count: args.frames.max(1), every: args.every };
    let a = check(&args.video, &args.reference, &args.candidate, &sel, &args.compare)?;
    match args.min_f1 {
        Some(min) if a.counts.f1() < min => {
            anyhow::bail!(
                "{} agrees with {} at F1 {:.3}, below --min-f1 {min}",
                args.candidate.display(),
                args.reference.display(),
                a.counts.f1()
            )
        }
        _ => Ok(()),
    }
}

/// `vibe-edge quantize`: calibration frames → .npy → quantize.py → agreement check.
pub fn quantize(args: &QuantizeArgs) -> anyhow::Result<()> {
    let kind: ModelKind = args.compare.kind.into();
    let fp32 = crate::detect::resolve_model(kind, args.model.as_deref())?;
    if args.frames == 0 {
        anyhow::bail!("--frames must be at least 1");
    }
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("output folder {}: {e}", dir.display()))?;
    }
    let sel = FrameSelection { start: args.start, count: args.frames, every: args.every };
    let t0 = std::time::Instant::now();
    let (n, data) = quantize::preprocessed_frames(&args.video, kind, &sel)?;
    let side = kind.input_spec().side;
    let npy = args.keep_calib.clone().unwrap_or_else(|| {
        let mut p = args.out.clone().into_os_string();
        p.push(".calib.npy");
        PathBuf::from(p)
    });
    quantize::write_npy(&npy, &[n, 3, side, side], &data)?;
    drop(data);
    eprintln!(
        "calibration: {n} frames of {} (from frame {}, every {}) preprocessed for {} into {} ({:.1} s)",
        args.video.display(),
        sel.start,
        sel.every.max(1),
        kind.name(),
        npy.display(),
        t0.elapsed().as_secs_f64()
    );
    let t1 = std::time::Instant::now();
    let result = quantize::run_script(&fp32, &args.out, &args.recipe, &args.weights, &npy);
    if args.keep_calib.is_none() {
        let _ = std::fs::remove_file(&npy);
    }
    let stdout = result?;
    for line in stdout.lines().filter(|l| !l.trim().is_empty()) {
        eprintln!("quantize.py: {line}");
    }
    eprintln!(
        "wrote {} (recipe {}, from {}; {:.1} s)",
        args.out.display(),
        args.recipe,
        fp32.display(),
        t1.elapsed().as_secs_f64()
    );
    if args.agree_frames == 0 {
        return Ok(());
    }
    // Honest check: other frames than the calibration's (a disjoint range of the same video,
    // or another video).
    let (video, start) = match &args.agree_video {
        Some(v) => (v.clone(), 0),
        None => (args.video.clone(), sel.end()),
    };
    let check_sel = FrameSelection { start, count: args.agree_frames, every: 1 };
    let a = check(&video, &fp32, &args.out, &check_sel, &args.compare)?;
    if a.counts.f1() < args.min_f1 {
        anyhow::bail!(
            "{} agrees with {} at F1 {:.3}, below --min-f1 {} (the file is kept; try another --recipe)",
            args.out.display(),
            fp32.display(),
            a.counts.f1(),
            args.min_f1
        );
    }
    Ok(())
}
