//! The `vibe-train` command line: [`Cli`] and [`dispatch`], which `main` calls after parsing.
//! Each command has a file here with its arguments and its `run` over a library entry point
//! (`train` holds `export` too, `eval` holds `rollout`); `score`, `vcam` and `report` keep their
//! few arguments beside their code.

pub mod appearance;
pub mod average;
pub mod batch;
pub mod bench;
pub mod calibrate;
pub mod eval;
pub mod prepare;
pub mod scene;
pub mod train;

use std::process::ExitCode;

/// The trainer's one progress bar: `{prefix} [bar] pos/len {unit} elapsed ETA {msg}` on the
/// terminal, hidden when `shown` is false.
pub fn progress_bar(shown: bool, len: u64, unit: &str, prefix: &str) -> indicatif::ProgressBar {
    if !shown {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len);
    let template = format!("{{prefix}} [{{bar:30}}] {{pos}}/{{len}} {unit} {{elapsed_precise}} ETA {{eta}} {{msg}}");
    b.set_style(
        indicatif::ProgressStyle::with_template(&template).unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    b.set_prefix(prefix.to_owned());
    b
}

use clap::{Parser, Subcommand};

/// vibe trainer: learns, from trajectories recorded by the edge, driving policies that behave like
/// the road users a traffic camera filmed, and exports them as ONNX for simulators.
///
/// Runs offline (nightly). Native parts (libtorch) come from scripts/setup.
#[derive(Parser, Debug)]
#[command(name = "vibe-train", version, about, long_about, propagate_version = true)]
pub struct Cli {
    /// The command.
    #[command(subcommand)]
    pub command: Command,
}

/// The commands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Check this host's native stack: trains a tiny network with libtorch and solves a bounded
    /// least-squares problem with clarabel, printing one line per check.
    ///
    /// Exits with status 1 if any check fails.
    Doctor,

    /// Calibrate a camera from landmarks marked in its image and on a map (or a satellite image):
    /// writes the camera TOML with the residual report, prints the per-landmark residuals (px and
    /// m) and the leave-one-out ground error, and optionally draws the map PNG.
    Calibrate(crate::cli::calibrate::CalibrateArgs),

    /// Score tracks against ground truth: CLEAR-MOT (MOTA, MOTP, FP, FN, ID switches,
    /// fragmentations, MT/PT/ML), IDF1 / IDP / IDR and HOTA (DetA, AssA), as py-motmetrics and
    /// TrackEval compute them.
    ///
    /// Give several --gt/--tracks pairs for one row per sequence plus an overall row.
    Score(crate::score::ScoreArgs),

    /// Run a benchmark and print its Markdown table.
    #[command(subcommand)]
    Bench(crate::cli::bench::BenchCommand),

    /// Write a built-in scene's files: map, true camera, landmarks and expert traffic.
    #[command(subcommand)]
    Scene(crate::cli::scene::SceneCommand),

    /// Prepare trajectory CSV (INTERACTION columns, any source) for learning: drop tracks that
    /// collide, jump or move implausibly for their class (and leave the road, with --scene),
    /// optionally smooth and resample, split by time into train / validation / test, and report
    /// what was dropped and why.
    Prepare(crate::cli::prepare::PrepareArgs),

    /// The virtual camera: project ground-truth trajectories through a camera into MOTChallenge
    /// detections with seeded, realistic faults (box jitter, occlusion by nearer agents, random
    /// misses, false positives, class confusion), and optionally the image-space ground truth.
    Vcam(crate::synth::vcam::VcamArgs),
    /// Train a driving policy (BC, GAIL, PS-GAIL or Horizon GAIL) from trajectories in a scene.
    Train(crate::cli::train::TrainArgs),
    /// Average a run's policy snapshots (stochastic weight averaging) into one weights file that
    /// eval and export take like a snapshot.
    Average(crate::cli::average::AverageArgs),
    /// Export a trained policy as ONNX (observation normalisation inside) with a JSON sidecar.
    Export(crate::cli::train::ExportArgs),
    /// Build the HTML report (report.html and PNG figures beside it) of training runs and,
    /// optionally, their evaluation, a tracking table and a calibration map.
    Report(crate::report::ReportArgs),
    /// Evaluate policies on held-out windows: every vehicle driven by the policy, the others
    /// played back, no termination on collision; JSDs of speed, occupancy and joint
    /// velocity-occupancy KDEs against the data, WOSAC-style realism, collision / off-road /
    /// goal-failure rates, the real-data floor; model selection on --val. Writes eval.json,
    /// eval.md and every rollout as trajectory CSV.
    Eval(crate::cli::eval::EvalArgs),
    /// Simulate one recorded window (trajectory CSV) with a policy: every vehicle enters at its
    /// first recorded state and leaves after its last recorded frame, same track ids.
    Rollout(crate::cli::eval::RolloutArgs),
    /// Train per-scene appearance embedders (one per class family) from crops directories
    /// (`vibe-edge crops`): Siamese CNN on tracklet pairs, contrastive loss; writes
    /// `<family>.onnx` for the edge's --appearance, appearance.json (held-out AUC, threshold at 1 %
    /// false matches), report.md, metrics.jsonl and roc.png.
    Appearance(crate::cli::appearance::AppearanceArgs),
    /// The nightly batch: a plan file (scenes, algorithms, seeds, budget) run as a dependency
    /// graph of content-addressed steps, on this machine or as Slurm jobs; only scenes with new
    /// trajectory files are trained again.
    Batch(crate::cli::batch::BatchArgs),
}

/// Run one command; a failure is printed as one line and exits 1.
pub fn dispatch(command: Command) -> ExitCode {
    match command {
        Command::Doctor => match vibe_shared::doctor::print_report(&crate::doctor::run_checks()) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::FAILURE,
            Err(e) => one_line(Err(e.into())),
        },
        Command::Calibrate(a) => one_line(crate::cli::calibrate::run(a)),
        Command::Prepare(a) => one_line(crate::cli::prepare::run_prepare(&a)),
        Command::Vcam(a) => one_line(crate::synth::vcam::run_cli(&a)),
        Command::Train(a) => one_line(crate::cli::train::run_train(&a)),
        Command::Average(a) => one_line(crate::cli::average::run(&a)),
        Command::Export(a) => one_line(crate::cli::train::run_export(&a)),
        Command::Report(a) => one_line(crate::report::run(&a)),
        Command::Eval(a) => one_line(crate::cli::eval::run_eval(&a)),
        Command::Rollout(a) => one_line(crate::cli::eval::run_rollout(&a)),
        Command::Appearance(a) => one_line(crate::cli::appearance::run(&a)),
        Command::Score(a) => one_line(crate::score::run(&a)),
        Command::Scene(c) => one_line(crate::cli::scene::run(c)),
        Command::Bench(c) => one_line(crate::cli::bench::run(c)),
        Command::Batch(a) => one_line(crate::cli::batch::run(a)),
    }
}

/// Prints an error as one line (with its causes) and exits 1. A closed standard output
/// (`| head`) ends the command quietly.
pub fn one_line(r: anyhow::Result<()>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if matches!(e.downcast_ref(), Some(vibe_shared::output::StdoutError::Closed)) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
