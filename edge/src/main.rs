//! `vibe-edge`: the roadside binary's command line. Thin: every command calls the library.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand, ValueEnum};
use vibe_edge::track::run::{
    camera_ground, detections_by_frame, track_detections, track_image_space, RunOptions, TrackerKind,
};
use vibe_edge::track::ViBeConfig;
use vibe_shared::formats::camera::read_camera;
use vibe_shared::formats::mot::{read_mot, write_mot, MotKind, MotRow};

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
    /// Offline post-processing: fill each track's gaps of up to N missing frames by linear
    /// interpolation (0: off).
    #[arg(long, value_name = "N", default_value_t = 0)]
    interpolate: u32,
    /// Strictly online output: leave out a track's rows from before its confirmation.
    #[arg(long)]
    online: bool,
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
        Command::Doctor => {
            if vibe_shared::doctor::print_report(&vibe_edge::doctor::run_checks()) {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
        Command::Track(args) => match track(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
    }
}

/// `vibe-edge track`: read, track (with a progress line on a terminal), write, summarise.
fn track(args: &TrackArgs) -> Result<(), vibe_shared::FormatError> {
    let started = Instant::now();
    let rows = read_mot(&args.detections, MotKind::Detections)?;
    let detections = detections_by_frame(&rows);
    let kind = match args.tracker {
        TrackerArg::Vibe => TrackerKind::ViBe,
        TrackerArg::Sort => TrackerKind::Sort,
        TrackerArg::Iou => TrackerKind::Iou,
    };
    let options = RunOptions {
        kind,
        vibe: ViBeConfig { backfill: !args.online, ..ViBeConfig::default() },
        interpolate: args.interpolate,
    };
    let terminal = std::io::stderr().is_terminal();
    let progress = |frame: u32, last: u32| {
        if terminal && (frame % 50 == 0 || frame == last) {
            eprint!("\rtracking: frame {frame}/{last}");
        }
    };
    let tracks = match &args.camera {
        Some(path) => {
            let camera = vibe_calib::Camera::from_file(&read_camera(path)?);
            if kind != TrackerKind::ViBe {
                return Err(vibe_shared::FormatError::file(
                    path,
                    "--camera works with --tracker vibe only (the baselines track in image space)",
                ));
            }
            track_detections(&detections, &options, camera_ground(&camera), progress)
        }
        None => track_image_space(&detections, &options, progress),
    };
    if terminal {
        eprintln!();
    }
    let out: Vec<MotRow> = tracks.iter().map(MotRow::from_track).collect();
    if out.is_empty() {
        return Err(vibe_shared::FormatError::file(&args.out, "no confirmed track to write (nothing written)"));
    }
    write_mot(&args.out, &out)?;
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
    Ok(())
}
