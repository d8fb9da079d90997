//! `vibe-edge bench`: the iceoryx2 hand-off against a socket, and the appearance embedder per
//! frame.

use std::path::PathBuf;
use std::time::Instant;

use opencv::core::Mat;
use opencv::prelude::*;
use vibe_shared::formats::crops::CropFamily;
use vibe_shared::{BBox, Detection};

use crate::appearance::{EmbedTimes, Embedder};
use crate::source::{FrameSource, VideoSource};

/// Arguments of `vibe-edge bench`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: BenchWhat,
}

/// The benchmarks.
#[derive(clap::Subcommand, Debug)]
pub enum BenchWhat {
    /// Hand-off of one frame: iceoryx2 zero-copy (loan, write header, send, receive, read one
    /// byte) vs copying the same frame through a Unix socket; prints a Markdown table.
    Ipc(crate::pipeline::bench::IpcArgs),
    /// The appearance embedder per frame (cutting the crops + one batched ONNX Runtime run) at
    /// 10 and 30 detections per frame on real frames; p50 / p99 as a Markdown table.
    Embed(EmbedBenchArgs),
}

/// `vibe-edge bench`.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    match &args.what {
        BenchWhat::Ipc(a) => crate::pipeline::bench::ipc(a),
        BenchWhat::Embed(a) => bench_embed(a),
    }
}

/// Arguments of `vibe-edge bench embed`.
#[derive(clap::Args, Debug, Clone)]
pub struct EmbedBenchArgs {
    /// Appearance model file or directory (as `track --appearance`).
    #[arg(long, value_name = "M")]
    pub model: PathBuf,
    /// Video whose frames the boxes are cut from (default: PETS09's vtest.avi from the shared
    /// data folder).
    #[arg(long, value_name = "V")]
    pub video: Option<PathBuf>,
    /// Frames measured per row (after 5 warm-up frames).
    #[arg(long, value_name = "N", default_value_t = 200)]
    pub frames: usize,
    /// ONNX Runtime intra-op threads.
    #[arg(long, value_name = "N", default_value_t = crate::detect::DEFAULT_THREADS)]
    pub threads: usize,
    /// Detections per frame to measure (repeatable; default 10 and 30).
    #[arg(long = "detections", value_name = "N")]
    pub per_frame: Vec<usize>,
    /// Seed of the boxes' placement.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// `vibe-edge bench embed`: the embedder's time per frame (cut + run) at 10 and 30 detections
/// per frame, boxes of pedestrian size (1:2.5, 60–160 px high) placed at random on real frames;
/// p50 and p99 as a Markdown table on stdout.
pub fn bench_embed(args: &EmbedBenchArgs) -> anyhow::Result<()> {
    let video = match &args.video {
        Some(v) => v.clone(),
        None => vibe_shared::reference::shared_dir().join("data/video/vtest.avi"),
    };
    let mut embedder = Embedder::load(&args.model, args.threads.max(1), 64)?;
    let mut source = VideoSource::open(&video)?;
    let (w, h) = source.size();
    let mut frames = Vec::new();
    let mut frame = Mat::default();
    while frames.len() < 50 {
        if source.next_frame(&mut frame)?.is_none() {
            break;
        }
        frames.push(frame.try_clone()?);
    }
    if frames.is_empty() {
        anyhow::bail!("{}: no frame decoded", video.display());
    }
    let counts = if args.per_frame.is_empty() { vec![10, 30] } else { args.per_frame.clone() };
    let mut state = args.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(1);
    let mut rand = move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let vehicles = embedder.has(CropFamily::Vehicle) && !embedder.has(CropFamily::Person);
    vibe_shared::outln!(
        "| model | detections/frame | frames | cut p50 ms | run p50 ms | total p50 ms | total p99 ms |"
    )?;
    vibe_shared::outln!("|---|---|---|---|---|---|---|")?;
    for &n in &counts {
        let mut totals = Vec::with_capacity(args.frames);
        let mut cuts = Vec::with_capacity(args.frames);
        let mut runs = Vec::with_capacity(args.frames);
        for i in 0..args.frames + 5 {
            let dets: Vec<Detection> = (0..n)
                .map(|_| {
                    let bh = 60.0 + 100.0 * rand();
                    let (bw, class) = if vehicles {
                        (bh * 1.8, Some(vibe_shared::RoadUserClass::Car))
                    } else {
                        (bh / 2.5, Some(vibe_shared::RoadUserClass::Pedestrian))
                    };
                    let x = rand() * (f64::from(w) - bw).max(1.0);
                    let y = rand() * (f64::from(h) - bh).max(1.0);
                    Detection { frame: 1, bbox: BBox::new(x, y, bw, bh), score: 0.9, class, ground: None }
                })
                .collect();
            let f = &frames[i % frames.len()];
            let mut times = EmbedTimes::default();
            let t0 = Instant::now();
            embedder.embed_timed(f, &dets, &mut times)?;
            let total = t0.elapsed();
            if i >= 5 {
                totals.push(total.as_secs_f64() * 1e3);
                cuts.push(times.cut.as_secs_f64() * 1e3);
                runs.push(times.run.as_secs_f64() * 1e3);
            }
        }
        let name = args.model.file_name().map_or_else(String::new, |f| f.to_string_lossy().into_owned());
        vibe_shared::outln!(
            "| {name} | {n} | {} | {:.2} | {:.2} | {:.2} | {:.2} |",
            totals.len(),
            quantile(&mut cuts, 0.5),
            quantile(&mut runs, 0.5),
            quantile(&mut totals.clone(), 0.5),
            quantile(&mut totals, 0.99)
        )?;
    }
    Ok(())
}

/// The `q` quantile (nearest rank) of `v`.
fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    v[i]
}
