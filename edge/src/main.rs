//! `vibe-edge`: the roadside binary's command line. Thin: every command calls the library.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand, ValueEnum};
use vibe_edge::track::run::{
    camera_ground, detections_by_frame, track_detections, track_detections_moving, track_detections_with_features,
    track_detections_with_features_moving, RunOptions, TrackerKind,
};
use vibe_edge::track::{ImageSpace, ViBeConfig};
use vibe_shared::formats::camera::read_camera;
use vibe_shared::formats::mot::{read_mot_or_empty, write_mot, MotKind, MotRow};

/// vibe edge: runs on the camera host. Reads frames, detects road users with an ONNX model,
/// tracks them on the ground plane and writes trajectory files safely to disk.
///
/// ONNX Runtime is loaded at run time from $ORT_DYLIB_PATH, else from the .deps/ folder that
/// scripts/setup filled when this binary was built, else from lib/ beside the binary.
#[derive(Parser, Debug)]
#[command(name = "vibe-edge", version, about, long_about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Check this host's native stack: ONNX Runtime runs a reference model, OpenCV writes and
    /// decodes a video through FFmpeg, iceoryx2 moves detection batches through shared memory.
    ///
    /// Prints one line per check; exits with status 1 if any check fails.
    Doctor,
    /// Track a MOTChallenge detection file (no video needed) and write the confirmed tracks as
    /// MOTChallenge text (`frame,id,x,y,w,h,1,class,-1,-1`).
    ///
    /// Detections are `frame,-1,x,y,w,h,score[,class,...]`, frames 1-based; column 8 is read as
    /// vibe's class code (files without one, such as MOT15's, are tracked as one class). A
    /// malformed line is reported with the file, the line and the field.
    Track(TrackArgs),
    /// Detect road users in a video with an ONNX COCO detector and write them as MOTChallenge
    /// text (`frame,-1,x,y,w,h,score,class,-1,-1`; frame = video frame + 1, class = vibe's code:
    /// car 0, bus 1, truck 2, pedestrian 3, bicycle/motorcycle 4).
    ///
    /// The model is `--model`, else the kind's default file (yolox_nano.onnx, fastestdet.onnx)
    /// from ../shared/models, the checkout's shared folder, or $VIBE_MODELS. A truncated video
    /// stops with an error after its last good frame; the detections before it are written.
    Detect(DetectArgs),
    /// Make an int8 model from a fp32 detector, calibrated on frames of your own video
    /// (preprocessed exactly as `detect` does), then check its agreement with the fp32 model on
    /// other frames (F1 of same-class boxes matched at IoU 0.5) and time both, interleaved.
    ///
    /// Runs scripts/python/quantize.py (ONNX Runtime's quantisation tools) with the project
    /// venv's Python ($VIBE_PYTHON). Exits 1 when the agreement F1 is below --min-f1.
    Quantize(vibe_edge::detect::cli::QuantizeArgs),
    /// Compare a candidate model (int8) with its reference (fp32) on frames of a video: F1,
    /// precision and recall of the candidate's boxes against the reference's (same class,
    /// IoU ≥ 0.5), and both models' inference times per frame, measured interleaved.
    Agree(vibe_edge::detect::cli::AgreeArgs),
    /// Run the edge pipeline from one configuration file: source → detector → tracker →
    /// exporter joined by iceoryx2 shared memory (frames zero-copy), as threads of this process
    /// (default) or as supervised stage processes (--processes). Exports crash-safe hourly
    /// trajectory CSV; serves Prometheus metrics and /healthz on metrics.port (loopback).
    Run(vibe_edge::supervisor::cli::RunArgs),
    /// Run one stage of the pipeline as this process (what `run --processes` starts).
    Stage(vibe_edge::supervisor::cli::StageArgs),
    /// Print the commented default configuration (--example) or check a file (--check).
    Config(vibe_edge::supervisor::cli::ConfigArgs),
    /// Benchmarks of the runtime (`bench ipc`: zero-copy frame hand-off vs a Unix socket;
    /// `bench embed`: the appearance embedder's time per frame).
    Bench(vibe_edge::supervisor::cli::BenchArgs),
    /// Cut training crops for the appearance model (`vibe-train appearance`): runs the IOU
    /// tracker over the detections, cuts every tracked detection's crop out of the video (video
    /// frame n = MOT frame n + 1) and writes a crops directory: crops.json, crops.csv,
    /// person.u8 / vehicle.u8 and contact_sheet.jpg (a few crops per tracklet, to look at).
    Crops(vibe_edge::appearance::cli::CropsArgs),
}

/// Arguments of `vibe-edge detect`.
#[derive(clap::Args, Debug)]
struct DetectArgs {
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
    #[arg(long, value_name = "IOU", default_value_t = vibe_edge::detect::DEFAULT_NMS_IOU)]
    nms_iou: f64,
    /// Suppress overlapping boxes across classes too (FastestDet's own demo does), instead of
    /// within each class only.
    #[arg(long)]
    nms_agnostic: bool,
    /// How the frame is resampled to the model input (default: bilinear; `area` is what
    /// FastestDet's own demo uses, a little more precise and several ms slower per frame).
    #[arg(long, value_enum)]
    resample: Option<vibe_edge::detect::cli::ResampleArg>,
    /// Also merge overlapping boxes of different vehicle classes (one vehicle called both car
    /// and truck) above this IoU, keeping the higher score; off by default.
    #[arg(long, value_name = "IOU")]
    merge_vehicles: Option<f64>,
    /// ONNX Runtime intra-op threads.
    #[arg(long, value_name = "N", default_value_t = vibe_edge::detect::DEFAULT_THREADS)]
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
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("`{s}`: expected WxH, e.g. 1280x720"))?;
    match (w.trim().parse::<i32>(), h.trim().parse::<i32>()) {
        (Ok(w), Ok(h)) if (1..=16384).contains(&w) && (1..=16384).contains(&h) => Ok((w, h)),
        _ => Err(format!("`{s}`: width and height must be whole numbers from 1 to 16384")),
    }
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

/// Arguments of `vibe-edge track`.
#[derive(clap::Args, Debug)]
struct TrackArgs {
    /// MOTChallenge detection file to track.
    #[arg(long, value_name = "det.txt")]
    detections: PathBuf,
    /// Where to write the tracks (MOTChallenge text).
    #[arg(long, value_name = "tracks.txt")]
    out: PathBuf,
    /// Track on the ground plane in metres through this camera file (vibe's camera TOML);
    /// without it the ViBe tracker works in image space. Baselines track in image space only.
    #[arg(long, value_name = "cam.toml")]
    camera: Option<PathBuf>,
    /// Which tracker: the ViBe tracker, or one of the baselines.
    #[arg(long, value_enum, default_value_t = TrackerArg::Vibe)]
    tracker: TrackerArg,
    /// Offline post-processing: fill each track's gaps of up to this many seconds by linear
    /// interpolation (0: off; converted to frames with the frame rate, see --fps).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0, value_parser = parse_seconds)]
    interpolate: f64,
    /// Strictly online output: leave out a track's rows from before its confirmation.
    #[arg(long)]
    online: bool,
    /// Also write the ground-plane tracks as trajectory CSV (INTERACTION columns, metres);
    /// needs --camera.
    #[arg(long, value_name = "trajectories.csv", requires = "camera")]
    trajectories: Option<PathBuf>,
    /// Frame rate of the detections (0.1 to 1000 frames per second): the tracker's lifetimes
    /// are seconds and become frames at this rate, and the trajectories' timestamps and
    /// velocities use it. Default: `frameRate` of a MOTChallenge `seqinfo.ini` beside the
    /// detections' `det/` folder, else the rate --video declares, else 15 (said on stderr).
    #[arg(long, value_name = "HZ", value_parser = parse_fps)]
    fps: Option<f64>,
    /// Appearance model (a file, or a directory with one model per class family as
    /// `vibe-train appearance` writes it): every frame's detections are embedded and the tracker
    /// uses the embeddings (ViBe: stage 1 and the appearance gates; Deep SORT: its appearance
    /// cascade). Needs --video.
    #[arg(long, value_name = "PATH", requires = "video")]
    appearance: Option<PathBuf>,
    /// The video the detections were made on (video frame n = MOT frame n + 1), for
    /// --appearance and --compensate.
    #[arg(long, value_name = "V")]
    video: Option<PathBuf>,
    /// Camera-motion compensation: estimate how the image moves between frames from the
    /// --video's pixels (sparse optical flow and a RANSAC similarity, as BoT-SORT does) and move
    /// the ViBe tracker's predictions with it, for a panning, swaying or zooming camera. Image
    /// space only (not with --camera); the baselines ignore it, as published.
    #[arg(long, requires = "video")]
    compensate: bool,
    /// Maximum cosine distance of an appearance match (with --appearance). Default: the
    /// model's `vibe.max_cosine` (its threshold at 1 % false matches; the person model's when a
    /// directory holds several), else 0.2.
    #[arg(long, value_name = "D")]
    max_cosine: Option<f32>,
    /// ONNX Runtime intra-op threads of the appearance model.
    #[arg(long, value_name = "N", default_value_t = vibe_edge::detect::DEFAULT_THREADS)]
    threads: usize,
}

/// The trackers `vibe-edge track` offers.
#[derive(ValueEnum, Clone, Copy, Debug)]
enum TrackerArg {
    /// The ViBe tracker: Kalman filter, appearance / IOU / nearest-neighbour stages.
    Vibe,
    /// SORT (max_age 1, min_hits 3, IoU 0.3).
    Sort,
    /// The IOU tracker of Bochinski et al. (sigma_l 0, sigma_h 0.5, sigma_iou 0.5, t_min 2).
    Iou,
    /// Deep SORT (Wojke et al. 2017: image-space Kalman filter, appearance cascade gated by the
    /// Mahalanobis distance, IOU for the rest; n_init 3, max_age 30), with --appearance the same
    /// model as the ViBe tracker's.
    DeepSort,
    /// ByteTrack (Zhang et al. 2022, its MOT17 settings: high score > 0.6, low > 0.1 continues
    /// tracks in a second association, new tracks from ≥ 0.7, lost tracks kept 30 frames at 30 fps).
    ByteTrack,
    /// OC-SORT (Cao et al. 2023, its repository's defaults: SORT plus observation-centric
    /// re-update, momentum and recovery; detections > 0.6, max_age 30, min_hits 3, IoU 0.3).
    OcSort,
}

/// A duration: a finite number of seconds ≥ 0 (at most a day).
fn parse_seconds(text: &str) -> Result<f64, String> {
    let s: f64 = text.trim().parse().map_err(|_| format!("not a number of seconds: {text:?}"))?;
    if !(0.0..=86_400.0).contains(&s) {
        return Err(format!("{s} s is out of range (0 to 86400 seconds)"));
    }
    Ok(s)
}

/// The frame rate `vibe-edge track` uses, and where it comes from: `--fps`, a MOTChallenge
/// `seqinfo.ini` beside the detections' folder (`<seq>/det/det.txt` → `<seq>/seqinfo.ini`), the
/// video's declared rate, else 15 Hz.
fn track_rate(args: &TrackArgs) -> anyhow::Result<(f64, String)> {
    if let Some(fps) = args.fps {
        return Ok((fps, "--fps".into()));
    }
    let ini = args.detections.parent().and_then(Path::parent).map(|seq| seq.join("seqinfo.ini"));
    if let Some(ini) = ini.filter(|p| p.is_file()) {
        let text = std::fs::read_to_string(&ini).map_err(|e| vibe_shared::FormatError::io(&ini, &e))?;
        for (n, line) in text.lines().enumerate() {
            let Some((key, value)) = line.split_once('=') else { continue };
            if key.trim().eq_ignore_ascii_case("frameRate") {
                let fps = parse_fps(value)
                    .map_err(|e| vibe_shared::FormatError::line(&ini, n + 1, format!("frameRate: {e}")))?;
                return Ok((fps, ini.display().to_string()));
            }
        }
    }
    if let Some(video) = &args.video {
        let fps = vibe_edge::source::VideoSource::open(video)?.fps();
        if FPS_RANGE.contains(&fps) {
            return Ok((fps, video.display().to_string()));
        }
    }
    Ok((15.0, "default; pass --fps for the detections' real rate".into()))
}

/// The frame rates `vibe-edge track` accepts, frames per second.
const FPS_RANGE: std::ops::RangeInclusive<f64> = 0.1..=1000.0;

/// A frame rate: a finite number of frames per second in [0.1, 1000].
fn parse_fps(text: &str) -> Result<f64, String> {
    let fps: f64 = text.trim().parse().map_err(|_| format!("not a number: {text:?}"))?;
    if !FPS_RANGE.contains(&fps) {
        return Err(format!("{text} is not a frame rate between 0.1 and 1000 frames per second"));
    }
    Ok(fps)
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    // iceoryx2 logs through its own logger; keep it to errors unless IOX2_LOG_LEVEL says otherwise.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let cli = Cli::parse();
    match cli.command {
        Command::Doctor => match vibe_shared::doctor::print_report(&vibe_edge::doctor::run_checks()) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::FAILURE,
            Err(e) => exit(Err(e.into())),
        },
        Command::Track(args) => exit(track(&args)),
        Command::Detect(args) => exit(detect(&args)),
        Command::Quantize(args) => exit(vibe_edge::detect::cli::quantize(&args)),
        Command::Agree(args) => exit(vibe_edge::detect::cli::agree(&args)),
        Command::Run(args) => exit(vibe_edge::supervisor::cli::run(&args)),
        Command::Stage(args) => exit(vibe_edge::supervisor::cli::stage(&args)),
        Command::Config(args) => exit(vibe_edge::supervisor::cli::config(&args)),
        Command::Bench(args) => exit(vibe_edge::supervisor::cli::bench(&args)),
        Command::Crops(args) => exit(crops(&args)),
    }
}

/// The exit code of a command, with its error as one line. A closed standard output (`| head`)
/// ends the command quietly, as a pipe's reader expects.
fn exit(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if matches!(e.downcast_ref(), Some(vibe_shared::output::StdoutError::Closed)) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// `vibe-edge crops`: cut, write, summarise (a progress bar on a terminal).
fn crops(args: &vibe_edge::appearance::cli::CropsArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let bar = progress_bar(std::io::stderr().is_terminal());
    let report = vibe_edge::appearance::cli::make_crops(args, |read, declared| {
        if declared > 0 && bar.length() != Some(declared) {
            bar.set_length(declared);
        }
        bar.set_position(read);
    })?;
    bar.finish_and_clear();
    if let Some((read, last)) = report.video_ended_early {
        eprintln!(
            "warning: {} ended after {read} frames but tracklets go on to frame {last}: their later crops are missing",
            args.video.display()
        );
    }
    let [p, v] = report.crops;
    eprintln!(
        "{} frames: {p} person and {v} vehicle crops of {} tracklets{} written to {} ({:.1} s)",
        report.manifest.frames,
        report.tracklets,
        if args.gt.is_some() {
            format!(", {} with a gt id ({} identities)", report.with_gt, report.gt_ids)
        } else {
            String::new()
        },
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// A progress bar on a terminal, hidden elsewhere.
fn progress_bar(terminal: bool) -> indicatif::ProgressBar {
    if !terminal {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(0);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} frames {per_sec}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// `vibe-edge track`: read, track (with a progress line on a terminal), write, summarise.
fn track(args: &TrackArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let inputs: Vec<&std::path::Path> =
        [Some(args.detections.as_path()), args.camera.as_deref(), args.video.as_deref()]
            .into_iter()
            .flatten()
            .collect();
    vibe_shared::output::check_output(&args.out, &inputs)?;
    if let (true, Some(path)) = (args.compensate, &args.camera) {
        return Err(vibe_shared::FormatError::file(
            path,
            "--compensate works in image space; with --camera the tracker works on the ground plane, where a moving camera needs a new calibration",
        )
        .into());
    }
    if let Some(path) = &args.trajectories {
        vibe_shared::output::check_output(path, &inputs)?;
        vibe_shared::output::refuse_inputs(path, &[&args.out])?;
    }
    let mut rows = read_mot_or_empty(&args.detections, MotKind::Detections)?;
    let repeated = vibe_edge::track::run::drop_repeated_rows(&mut rows);
    if repeated > 0 {
        eprintln!(
            "warning: {}: {repeated} rows repeat an earlier row exactly; tracked once",
            args.detections.display()
        );
    }
    if rows.is_empty() {
        eprintln!("warning: {} holds no detection", args.detections.display());
    }
    let detections = detections_by_frame(&rows);
    let kind = match args.tracker {
        TrackerArg::Vibe => TrackerKind::ViBe,
        TrackerArg::Sort => TrackerKind::Sort,
        TrackerArg::Iou => TrackerKind::Iou,
        TrackerArg::DeepSort => TrackerKind::DeepSort,
        TrackerArg::ByteTrack => TrackerKind::ByteTrack,
        TrackerArg::OcSort => TrackerKind::OcSort,
    };
    let (fps, fps_from) = track_rate(args)?;
    eprintln!("frame rate: {fps} Hz ({fps_from})");
    let mut options = RunOptions {
        kind,
        vibe: ViBeConfig {
            backfill: !args.online,
            frame_rate: fps,
            max_cosine: args.max_cosine.unwrap_or(ViBeConfig::default().max_cosine),
            ..ViBeConfig::default()
        },
        interpolate_s: args.interpolate,
    };
    let terminal = std::io::stderr().is_terminal();
    let progress = |frame: u32, last: u32| {
        if terminal && (frame % 50 == 0 || frame == last) {
            eprint!("\rtracking: frame {frame}/{last}");
        }
    };
    let camera = match &args.camera {
        Some(path) => {
            if kind != TrackerKind::ViBe {
                return Err(vibe_shared::FormatError::file(
                    path,
                    "--camera works with --tracker vibe only (the baselines track in image space)",
                )
                .into());
            }
            Some(vibe_calib::Camera::from_file(&read_camera(path)?))
        }
        None => None,
    };
    if args.video.is_some() && args.appearance.is_none() && !args.compensate {
        anyhow::bail!("--video is read for --appearance or --compensate; give one of them (or leave --video out)");
    }
    let motion = match (&args.video, args.compensate) {
        (Some(video), true) => {
            if kind != TrackerKind::ViBe {
                eprintln!("warning: --compensate: only the ViBe tracker compensates camera motion; {kind:?} tracks without it");
            }
            let last = detections.last().map_or(0, |d| d.frame);
            let bar = progress_bar(terminal);
            bar.set_length(u64::from(last));
            bar.set_message("camera motion");
            let m = vibe_edge::source::gmc::video_motions(video, last, |f| bar.set_position(u64::from(f)))?;
            bar.finish_and_clear();
            let known = m.iter().filter(|m| m.is_some()).count();
            eprintln!(
                "camera motion: estimated for {known} of {} frame pairs of {}",
                last.saturating_sub(1),
                video.display()
            );
            m
        }
        _ => Vec::new(),
    };
    let mut embedded = None;
    let tracks = match (&args.appearance, &args.video) {
        (Some(model), Some(video)) => {
            if !matches!(kind, TrackerKind::ViBe | TrackerKind::DeepSort) {
                anyhow::bail!(
                    "--appearance works with --tracker vibe or deep-sort (SORT, ByteTrack, OC-SORT and the IOU tracker take none)"
                );
            }
            let embedder = vibe_edge::appearance::Embedder::load(model, args.threads.max(1), 64)?;
            for family in vibe_shared::formats::crops::CropFamily::ALL {
                let used = detections.iter().any(|d| vibe_shared::formats::crops::CropFamily::of(d.class) == family);
                if used && !embedder.has(family) {
                    eprintln!(
                        "warning: no {family} appearance model in {}: {family} detections are tracked without appearance",
                        model.display()
                    );
                }
            }
            options.vibe.feature_dim = embedder.dim();
            match (args.max_cosine, embedder.max_cosine()) {
                (Some(c), _) => eprintln!("appearance: max cosine distance {c} (--max-cosine)"),
                (None, Some((c, info))) => {
                    options.vibe.max_cosine = c;
                    eprintln!("appearance: max cosine distance {c} (vibe.max_cosine of {})", info.path.display());
                }
                (None, None) => eprintln!(
                    "appearance: max cosine distance {} (default; the model carries no vibe.max_cosine)",
                    options.vibe.max_cosine
                ),
            }
            let source = vibe_edge::source::VideoSource::open(video)?;
            let mut features =
                vibe_edge::appearance::VideoEmbeddings::new(source, video.display().to_string(), embedder);
            let run = match &camera {
                Some(c) => {
                    track_detections_with_features(&detections, &options, camera_ground(c), &mut features, progress)?
                }
                None => track_detections_with_features_moving(
                    &detections,
                    &options,
                    ImageSpace,
                    &mut features,
                    &motion,
                    progress,
                )?,
            };
            embedded = Some((run.stage_counts, features.times(), features.frames_embedded()));
            run.tracks
        }
        _ => match &camera {
            Some(c) => track_detections(&detections, &options, camera_ground(c), progress),
            None => track_detections_moving(&detections, &options, ImageSpace, &motion, progress),
        },
    };
    if terminal {
        eprintln!();
    }
    let out: Vec<MotRow> = tracks.iter().map(MotRow::from_track).collect();
    if out.is_empty() {
        eprintln!("warning: no confirmed track; {} is empty", args.out.display());
    }
    write_mot(&args.out, &out)?;
    if let Some(path) = &args.trajectories {
        let points = vibe_edge::track::run::tracks_to_trajectories(&tracks, fps);
        vibe_shared::formats::trajectory::write_trajectories(
            path,
            &vibe_shared::formats::trajectory::TrajectoryTable::from_points(points),
        )?;
    }
    let frames = detections.last().map_or(0, |d| d.frame);
    let ids = {
        let mut ids: Vec<u32> = tracks.iter().map(|t| t.id).collect();
        ids.sort_unstable();
        ids.dedup();
        ids.len()
    };
    eprintln!(
        "tracked {frames} frames, {} detections: {ids} tracks, {} rows written to {} ({:.0} ms)",
        detections.len(),
        out.len(),
        args.out.display(),
        started.elapsed().as_secs_f64() * 1e3
    );
    if let Some(([s1, s2, s3], times, n)) = embedded {
        let per = |d: std::time::Duration| if n == 0 { 0.0 } else { d.as_secs_f64() * 1e3 / n as f64 };
        eprintln!(
            "appearance: {n} frames embedded (per frame: cut {:.2} ms, run {:.2} ms); matches by stage: appearance {s1}, IOU {s2}, nearest {s3}",
            per(times.cut),
            per(times.run)
        );
    }
    Ok(())
}

/// `vibe-edge detect`: open, detect (with a progress line on a terminal), write, summarise.
fn detect(args: &DetectArgs) -> anyhow::Result<()> {
    use vibe_edge::detect::{run, Detector, DetectorConfig, ModelKind, NmsMode, ScoreThresholds};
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
    let spec = vibe_edge::source::SourceSpec::parse(&args.video);
    let mut source = vibe_edge::source::VideoSource::open_spec(&spec)?;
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
        let mut live = vibe_edge::source::live::LiveReader::start(source);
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
