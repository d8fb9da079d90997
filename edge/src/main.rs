//! `vibe-edge`: the roadside binary's command line. Thin: it parses, dispatches to the library
//! (`vibe_edge::cli`, one file per command) and prints the
//! one error line.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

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
    Track(vibe_edge::cli::track::TrackArgs),
    /// Detect road users in a video with an ONNX COCO detector and write them as MOTChallenge
    /// text (`frame,-1,x,y,w,h,score,class,-1,-1`; frame = video frame + 1, class = vibe's code:
    /// car 0, bus 1, truck 2, pedestrian 3, bicycle/motorcycle 4).
    ///
    /// The model is `--model`, else the kind's default file (yolox_nano.onnx, fastestdet.onnx)
    /// from ../shared/models, the checkout's shared folder, or $VIBE_MODELS. A truncated video
    /// stops with an error after its last good frame; the detections before it are written.
    Detect(vibe_edge::cli::detect::DetectArgs),
    /// Make an int8 model from a fp32 detector, calibrated on frames of your own video
    /// (preprocessed exactly as `detect` does), then check its agreement with the fp32 model on
    /// other frames (F1 of same-class boxes matched at IoU 0.5) and time both, interleaved.
    ///
    /// Runs scripts/python/quantize.py (ONNX Runtime's quantisation tools) with the project
    /// venv's Python ($VIBE_PYTHON). Exits 1 when the agreement F1 is below --min-f1.
    Quantize(vibe_edge::cli::quantize::QuantizeArgs),
    /// Compare a candidate model (int8) with its reference (fp32) on frames of a video: F1,
    /// precision and recall of the candidate's boxes against the reference's (same class,
    /// IoU ≥ 0.5), and both models' inference times per frame, measured interleaved.
    Agree(vibe_edge::cli::quantize::AgreeArgs),
    /// Run the edge pipeline from one configuration file: source → detector → tracker →
    /// exporter joined by iceoryx2 shared memory (frames zero-copy), as threads of this process
    /// (default) or as supervised stage processes (--processes). Exports crash-safe hourly
    /// trajectory CSV; serves Prometheus metrics and /healthz on metrics.port (loopback).
    Run(vibe_edge::cli::run::RunArgs),
    /// Ship the export folder's completed hour files to the trainer (`[ship] dest`: rsync over
    /// ssh to user@host:/folder, or a local folder): each verified by size and SHA-256 before its
    /// `.shipped` marker is written; retried with back-off; the open hour is never shipped.
    Ship(vibe_edge::cli::ship::ShipArgs),
    /// Run one stage of the pipeline as this process (what `run --processes` starts).
    Stage(vibe_edge::cli::run::StageArgs),
    /// Print the commented default configuration (--example) or check a file (--check).
    Config(vibe_edge::cli::config::ConfigArgs),
    /// Benchmarks of the runtime (`bench ipc`: zero-copy frame hand-off vs a Unix socket;
    /// `bench embed`: the appearance embedder's time per frame).
    Bench(vibe_edge::cli::bench::BenchArgs),
    /// Cut training crops for the appearance model (`vibe-train appearance`): runs the IOU
    /// tracker over the detections, cuts every tracked detection's crop out of the video (video
    /// frame n = MOT frame n + 1) and writes a crops directory: crops.json, crops.csv,
    /// person.u8 / vehicle.u8 and contact_sheet.jpg (a few crops per tracklet, to look at).
    Crops(vibe_edge::appearance::crops::CropsArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let level = match &cli.command {
        Command::Run(a) => vibe_edge::config::log_level(&a.config),
        Command::Stage(a) => vibe_edge::config::log_level(&a.config),
        Command::Ship(a) => vibe_edge::config::log_level(&a.config),
        _ => None,
    };
    vibe_edge::logging::init(level.as_deref());
    // iceoryx2 logs through its own logger; keep it to errors unless IOX2_LOG_LEVEL says otherwise.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    match cli.command {
        Command::Doctor => match vibe_shared::doctor::print_report(&vibe_edge::doctor::run_checks()) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::FAILURE,
            Err(e) => exit(Err(e.into())),
        },
        Command::Track(args) => exit(vibe_edge::cli::track::run(&args)),
        Command::Detect(args) => exit(vibe_edge::cli::detect::run(&args)),
        Command::Quantize(args) => exit(vibe_edge::cli::quantize::quantize(&args)),
        Command::Agree(args) => exit(vibe_edge::cli::quantize::agree(&args)),
        Command::Run(args) => exit(vibe_edge::cli::run::run(&args)),
        Command::Stage(args) => exit(vibe_edge::cli::run::stage(&args)),
        Command::Ship(args) => exit(vibe_edge::cli::ship::run(&args)),
        Command::Config(args) => exit(vibe_edge::cli::config::run(&args)),
        Command::Bench(args) => exit(vibe_edge::cli::bench::run(&args)),
        Command::Crops(args) => exit(vibe_edge::cli::crops::run(&args)),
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
