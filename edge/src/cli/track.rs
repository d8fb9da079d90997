//! `vibe-edge track`: a MOTChallenge detection file through a tracker into MOTChallenge tracks
//! (and, with a camera, trajectories on the ground).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::ValueEnum;

use crate::track::run::{
    camera_ground, detections_by_frame, track_detections, track_detections_moving, track_detections_with_features,
    track_detections_with_features_moving, RunOptions, TrackerKind,
};
use crate::track::{ImageSpace, ViBeConfig};
use vibe_shared::formats::camera::read_camera;
use vibe_shared::formats::mot::{read_mot_or_empty, write_mot, MotKind, MotRow};

use super::progress_bar;

/// Arguments of `vibe-edge track`.
#[derive(clap::Args, Debug)]
pub struct TrackArgs {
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
    /// space only (not with --camera); the baselines ignore it, as published. Without --video,
    /// the ViBe tracker in image space compensates by default when the detections sit in a
    /// MOTChallenge sequence with its frames (`<seq>/det/det.txt` beside `<seq>/img1/`).
    #[arg(long, requires = "video")]
    compensate: bool,
    /// Do not look for the sequence's frames (`<seq>/img1/`): no camera-motion compensation
    /// unless --video and --compensate ask for it.
    #[arg(long, conflicts_with = "compensate")]
    no_compensate: bool,
    /// Maximum cosine distance of an appearance match (with --appearance). Default: the
    /// model's `vibe.max_cosine` (its threshold at 1 % false matches; the person model's when a
    /// directory holds several), else 0.2.
    #[arg(long, value_name = "D")]
    max_cosine: Option<f32>,
    /// ONNX Runtime intra-op threads of the appearance model.
    #[arg(long, value_name = "N", default_value_t = crate::detect::DEFAULT_THREADS)]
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
        let fps = crate::source::VideoSource::open(video)?.fps();
        if FPS_RANGE.contains(&fps) {
            return Ok((fps, video.display().to_string()));
        }
    }
    Ok((15.0, "default; pass --fps for the detections' real rate".into()))
}

/// The frames of a MOTChallenge sequence, when the detections sit in one (`<seq>/det/det.txt`
/// beside `<seq>/img1/`) and the run could use them: the ViBe tracker in image space, no
/// --video given, compensation not turned off.
fn sequence_frames(args: &TrackArgs) -> Option<PathBuf> {
    if args.video.is_some() || args.camera.is_some() || args.no_compensate || !matches!(args.tracker, TrackerArg::Vibe)
    {
        return None;
    }
    let img1 = args.detections.parent()?.parent()?.join("img1");
    img1.is_dir().then_some(img1)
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

/// `vibe-edge track`: read, track (with a progress line on a terminal), write, summarise.
/// Run `vibe-edge track`.
pub fn run(args: &TrackArgs) -> anyhow::Result<()> {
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
    let repeated = crate::track::run::drop_repeated_rows(&mut rows);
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
    let found = sequence_frames(args);
    let (motion_video, compensate) = match (&args.video, &found) {
        (Some(v), _) => (Some(v.as_path()), args.compensate),
        (None, Some(frames)) => {
            eprintln!(
                "camera motion: from the sequence's frames {} (--no-compensate to track without)",
                frames.display()
            );
            (Some(frames.as_path()), true)
        }
        _ => (None, false),
    };
    let motion = match (motion_video, compensate) {
        (Some(video), true) => {
            if kind != TrackerKind::ViBe {
                eprintln!("warning: --compensate: only the ViBe tracker compensates camera motion; {kind:?} tracks without it");
            }
            let last = detections.last().map_or(0, |d| d.frame);
            let bar = progress_bar(terminal);
            bar.set_length(u64::from(last));
            bar.set_message("camera motion");
            let m = match crate::source::gmc::video_motions(video, last, |f| bar.set_position(u64::from(f))) {
                Ok(m) => m,
                // frames nobody asked for: a folder that cannot be read is not worth the run
                Err(e) if args.video.is_none() => {
                    bar.finish_and_clear();
                    eprintln!("warning: camera motion: {e:#}; tracking without compensation");
                    Vec::new()
                }
                Err(e) => return Err(e),
            };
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
            let embedder = crate::appearance::Embedder::load(model, args.threads.max(1), 64)?;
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
            let source = crate::source::VideoSource::open(video)?;
            let mut features = crate::appearance::VideoEmbeddings::new(source, video.display().to_string(), embedder);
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
        let table = crate::track::run::tracks_to_table(&tracks, fps);
        vibe_shared::formats::trajectory::write_trajectories(path, &table)?;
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
