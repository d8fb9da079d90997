//! `vibe-edge detect`: a video through the ONNX detector into MOTChallenge detections.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

use clap::ValueEnum;

use vibe_shared::formats::mot::write_mot;

/// Arguments of `vibe-edge detect`.
#[derive(clap::Args, Debug)]
pub struct DetectArgs {
    /// Video to read: a file (anything OpenCV's FFmpeg backend opens), a stream URL
    /// (rtsp://, http://, …; reopened with back-off when it drops) or a V4L2 camera
    /// (/dev/videoN). Live sources run until lost or --max-frames; rows are written at the end.
    #[arg(long, value_name = "V")]
    video: String,
    /// Where to write the detections (MOTChallenge text); required unless --bench.
    #[arg(long, value_name = "det.txt", required_unless_present = "bench")]
    out: Option<PathBuf>,
    /// ONNX model file (default: the kind's default file from the model folders).
    #[arg(long, value_name = "M")]
    model: Option<PathBuf>,
    /// Model family of the file: its preprocessing and output layout.
    #[arg(long, value_enum, default_value_t = KindArg::Yolox)]
    kind: KindArg,
    /// Also write the detected frames with boxes, classes and scores drawn (MPEG-4 video).
    #[arg(long, value_name = "out.mp4")]
    overlay: Option<PathBuf>,
    /// Detect on every N-th frame only (frames 0, N, 2N, …).
    #[arg(long, value_name = "N", default_value_t = 1)]
    every: u64,
    /// Detect at this rate (frames/s) chosen by the frames' timestamps: surplus frames of a
    /// faster video are skipped evenly, a slower video keeps every frame (instead of --every).
    #[arg(long, value_name = "HZ", conflicts_with = "every")]
    rate: Option<f64>,
    /// Minimum score for every class.
    #[arg(long, value_name = "T", default_value_t = 0.3)]
    score: f32,
    /// Minimum score for one class, overriding --score (repeatable), e.g. `--class-score car=0.5`.
    #[arg(long, value_name = "CLASS=T", value_parser = parse_class_score)]
    class_score: Vec<(vibe_shared::RoadUserClass, f32)>,
    /// IoU above which NMS drops the weaker box of the same class.
    #[arg(long, value_name = "IOU", default_value_t = crate::detect::DEFAULT_NMS_IOU)]
    nms_iou: f64,
    /// Suppress overlapping boxes across classes too (FastestDet's own demo does), instead of
    /// within each class only.
    #[arg(long)]
    nms_agnostic: bool,
    /// How the frame is resampled to the model input (default: bilinear; `area` is what
    /// FastestDet's own demo uses, a little more precise and several ms slower per frame).
    #[arg(long, value_enum)]
    resample: Option<super::quantize::ResampleArg>,
    /// Also merge overlapping boxes of different vehicle classes (one vehicle called both car
    /// and truck) above this IoU, keeping the higher score; off by default.
    #[arg(long, value_name = "IOU")]
    merge_vehicles: Option<f64>,
    /// ONNX Runtime intra-op threads.
    #[arg(long, value_name = "N", default_value_t = crate::detect::DEFAULT_THREADS)]
    threads: usize,
    /// Resize every decoded frame to WxH before detection (e.g. 1280x720, to time a larger
    /// camera with a smaller clip; the resize is timed with decoding).
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    resize: Option<(i32, i32)>,
    /// Read at most this many frames.
    #[arg(long, value_name = "N")]
    max_frames: Option<u64>,
    /// Print one Markdown table row of per-stage times per frame (decode, preprocess, inference,
    /// decode+NMS); the first detected frame is a warm-up and is not counted.
    #[arg(long)]
    bench: bool,
}

/// The detector families `vibe-edge detect` offers.
#[derive(ValueEnum, Clone, Copy, Debug)]
enum KindArg {
    /// YOLOX (416×416 letterbox, BGR 0–255).
    Yolox,
    /// FastestDet (352×352 resize, BGR / 255).
    Fastestdet,
}

fn parse_size(s: &str) -> Result<(i32, i32), String> {
    // 16384 fits an i32
    vibe_shared::geom::parse_wxh(s, 1..=16384).map(|(w, h)| (w as i32, h as i32))
}

fn parse_class_score(s: &str) -> Result<(vibe_shared::RoadUserClass, f32), String> {
    let (class, t) = s.split_once('=').ok_or_else(|| format!("`{s}`: expected CLASS=T, e.g. car=0.5"))?;
    let class = class.parse().map_err(|e| format!("`{s}`: {e}"))?;
    let t: f32 = t.trim().parse().map_err(|_| format!("`{s}`: the threshold is not a number"))?;
    if !(0.0..=1.0).contains(&t) {
        return Err(format!("`{s}`: the threshold must be in [0, 1]"));
    }
    Ok((class, t))
}

/// `vibe-edge detect`: open, detect (with a progress line on a terminal), write, summarise.
/// Run `vibe-edge detect`.
pub fn run(args: &DetectArgs) -> anyhow::Result<()> {
    use crate::detect::{run, Detector, DetectorConfig, ModelKind, NmsMode, ScoreThresholds};
    let started = Instant::now();
    if !(0.0..=1.0).contains(&args.score) {
        anyhow::bail!("--score {} must be in [0, 1]", args.score);
    }
    if !(0.0..=1.0).contains(&args.nms_iou) || args.merge_vehicles.is_some_and(|v| !(0.0..=1.0).contains(&v)) {
        anyhow::bail!("--nms-iou and --merge-vehicles must be in [0, 1]");
    }
    let mut thresholds = ScoreThresholds::uniform(args.score);
    for &(class, t) in &args.class_score {
        thresholds.0[usize::from(class.code())] = t;
    }
    let config = DetectorConfig {
        kind: match args.kind {
            KindArg::Yolox => ModelKind::Yolox,
            KindArg::Fastestdet => ModelKind::FastestDet,
        },
        model: args.model.clone(),
        thresholds,
        nms_iou: args.nms_iou,
        nms_mode: if args.nms_agnostic { NmsMode::Agnostic } else { NmsMode::ClassAware },
        merge_vehicles_iou: args.merge_vehicles,
        threads: args.threads.max(1),
        resample: args.resample.map(Into::into),
        ..DetectorConfig::default()
    };
    if let Some(out) = &args.out {
        let video = std::path::Path::new(&args.video);
        let inputs: Vec<&std::path::Path> = [Some(video), args.model.as_deref()].into_iter().flatten().collect();
        vibe_shared::output::check_output(out, &inputs)?;
    }
    let spec = crate::source::SourceSpec::parse(&args.video);
    let mut source = crate::source::VideoSource::open_spec(&spec)?;
    let size = args.resize.unwrap_or_else(|| source.size());
    let mut detector = Detector::new(&config)?;
    let options = run::VideoOptions {
        every: args.every,
        rate_hz: args.rate,
        overlay: args.overlay.clone(),
        max_frames: args.max_frames,
        resize: args.resize,
    };
    let terminal = std::io::stderr().is_terminal();
    let progress = |read: u64, declared: u64| {
        if terminal && (read % 25 == 0 || read == declared) {
            match declared {
                0 => eprint!("\rdetecting: frame {read}"),
                _ => eprint!("\rdetecting: frame {read}/{declared}"),
            }
        }
    };
    if args.bench {
        // Warm-up on a blank frame of the source's size: the first run of a session pays for
        // its memory planning; keep it out of the table.
        let (w, h) = size;
        let blank =
            opencv::core::Mat::new_rows_cols_with_default(h, w, opencv::core::CV_8UC3, opencv::core::Scalar::all(0.0))?;
        detector.detect(&blank)?;
    }
    // A live source is read on its own thread, newest frame first (drops counted); a file is
    // read frame by frame.
    let (mut report, dropped) = if spec.is_live() {
        let mut live = crate::source::live::LiveReader::start(source);
        let report = run::detect_video(&mut live, &mut detector, &options, progress)?;
        (report, Some(live.dropped()))
    } else {
        (run::detect_video(&mut source, &mut detector, &options, progress)?, None)
    };
    if terminal {
        eprintln!();
    }
    if let Some(out) = &args.out {
        // No rows is a valid, empty file (a quiet street), announced below.
        write_mot(out, &report.rows)?;
    }
    let per = |d: std::time::Duration, n: u64| if n == 0 { 0.0 } else { d.as_secs_f64() * 1e3 / n as f64 };
    let (n, s) = (report.frames_detected, report.stages);
    let (dec, pre, inf, post) =
        (per(report.decode, report.frames_read), per(s.preprocess, n), per(s.inference, n), per(s.postprocess, n));
    let total = dec + pre + inf + post;
    if args.bench {
        let (w, h) = size;
        vibe_shared::outln!(
            "| {} | {} | {w}×{h} | {} | {n} | {dec:.2} | {pre:.2} | {inf:.2} | {post:.2} | {total:.2} | {:.0} |",
            detector.model_path().file_name().map_or_else(String::new, |f| f.to_string_lossy().into_owned()),
            config.kind.name(),
            config.threads,
            if total > 0.0 { 1e3 / total } else { 0.0 }
        )?;
    }
    eprintln!(
        "detected {} of {} frames{} ({}): {} boxes{}; per frame: decode {dec:.2} ms, preprocess {pre:.2} ms, inference {inf:.2} ms, decode+NMS {post:.2} ms ({:.0} ms in all)",
        n,
        report.frames_read,
        dropped.map_or_else(String::new, |d| format!(" ({d} more dropped while the detector was busy)")),
        detector.model_path().display(),
        report.rows.len(),
        args.out.as_ref().map_or_else(String::new, |o| format!(" written to {}", o.display())),
        started.elapsed().as_secs_f64() * 1e3
    );
    if report.rows.is_empty() {
        eprintln!(
            "warning: no road user detected in {n} frames at these thresholds{}",
            args.out.as_ref().map_or_else(String::new, |o| format!("; {} is empty", o.display()))
        );
    }
    match report.stopped.take() {
        Some(e) => Err(e.into()),
        None => Ok(()),
    }
}
