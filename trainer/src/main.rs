//! `vibe-train`: the trainer's command line. Thin: every command calls the library.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// vibe trainer: learns, from trajectories recorded by the edge, driving policies that behave like
/// the road users a traffic camera filmed, and exports them as ONNX for simulators.
///
/// Runs offline (nightly). Native parts (libtorch) come from scripts/setup.
#[derive(Parser, Debug)]
#[command(name = "vibe-train", version, about, long_about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Check this host's native stack: trains a tiny network with libtorch and solves a bounded
    /// least-squares problem with clarabel, printing one line per check.
    ///
    /// Exits with status 1 if any check fails.
    Doctor,

    /// Calibrate a camera from landmarks marked in its image and on a map (or a satellite image):
    /// writes the camera TOML with the residual report, prints the per-landmark residuals (px and
    /// m) and the leave-one-out ground error, and optionally draws the map PNG.
    Calibrate(CalibrateArgs),

    /// Score tracks against ground truth: CLEAR-MOT (MOTA, MOTP, FP, FN, ID switches,
    /// fragmentations, MT/PT/ML), IDF1 / IDP / IDR and HOTA (DetA, AssA), as py-motmetrics and
    /// TrackEval compute them.
    ///
    /// Give several --gt/--tracks pairs for one row per sequence plus an overall row.
    Score(vibe_trainer::score::ScoreArgs),

    /// Run a benchmark and print its Markdown table.
    #[command(subcommand)]
    Bench(BenchCommand),

    /// Write a built-in scene's files: map, true camera, landmarks and expert traffic.
    #[command(subcommand)]
    Scene(SceneCommand),

    /// Prepare trajectory CSV (INTERACTION columns, any source) for learning: drop tracks that
    /// collide, jump or move implausibly for their class (and leave the road, with --scene),
    /// optionally smooth and resample, split by time into train / validation / test, and report
    /// what was dropped and why.
    Prepare(vibe_trainer::prepare::cli::PrepareArgs),

    /// The virtual camera: project ground-truth trajectories through a camera into MOTChallenge
    /// detections with seeded, realistic faults (box jitter, occlusion by nearer agents, random
    /// misses, false positives, class confusion), and optionally the image-space ground truth.
    Vcam(vibe_trainer::synth::vcam::VcamArgs),
    /// Train a driving policy (BC, GAIL, PS-GAIL or Horizon GAIL) from trajectories in a scene.
    Train(vibe_trainer::learn::cli::TrainArgs),
    /// Export a trained policy as ONNX (observation normalisation inside) with a JSON sidecar.
    Export(vibe_trainer::learn::cli::ExportArgs),
    /// Build the HTML report (report.html and PNG figures beside it) of training runs and,
    /// optionally, their evaluation, a tracking table and a calibration map.
    Report(vibe_trainer::report::ReportArgs),
    /// Evaluate policies on held-out windows: every vehicle driven by the policy, the others
    /// played back, no termination on collision; JSDs of speed, occupancy and joint
    /// velocity-occupancy KDEs against the data, WOSAC-style realism, collision / off-road /
    /// goal-failure rates, the real-data floor; model selection on --val. Writes eval.json,
    /// eval.md and every rollout as trajectory CSV.
    Eval(vibe_trainer::eval::cli::EvalArgs),
    /// Simulate one recorded window (trajectory CSV) with a policy: every vehicle enters at its
    /// first recorded state and leaves after its last recorded frame, same track ids.
    Rollout(vibe_trainer::eval::cli::RolloutArgs),
    /// Train per-scene appearance embedders (one per class family) from crops directories
    /// (`vibe-edge crops`): Siamese CNN on tracklet pairs, contrastive loss; writes
    /// `<family>.onnx` for the edge's --appearance, appearance.json (held-out AUC, threshold at 1 %
    /// false matches), report.md, metrics.jsonl and roc.png.
    Appearance(vibe_trainer::appearance::cli::AppearanceArgs),
}

#[derive(Subcommand, Debug)]
enum SceneCommand {
    /// Import a Lanelet2 map (OSM XML: INTERACTION, inD, rounD) as a scene GeoJSON: road lanelets
    /// and areas become road, crosswalk lanelets and pedestrian-marking pairs crosswalks, islands
    /// and keepout areas obstacles, lanelets that leave the map numbered exits.
    ImportLanelet2(vibe_trainer::prepare::cli::ImportLanelet2Args),
    /// The built-in four-arm roundabout: writes scene.geojson, camera.toml (the true camera),
    /// landmarks.csv (true positions) and trajectories.csv (rule-based expert traffic at 15 Hz),
    /// then prints the traffic's speed and time-gap distributions.
    Builtin {
        /// Output folder (created if missing).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Minutes of traffic.
        #[arg(long, default_value_t = 10.0)]
        minutes: f64,
        /// Seed of the traffic (arrivals, drivers, exits, pedestrians).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Mean car arrivals per hour on each arm.
        #[arg(long, default_value_t = 240.0)]
        cars_per_hour: f64,
        /// Mean pedestrian arrivals per hour at each crosswalk.
        #[arg(long, default_value_t = 60.0)]
        pedestrians_per_hour: f64,
        /// Where to draw the speed and time-gap histograms (PNG).
        #[arg(long)]
        plot: Option<std::path::PathBuf>,
        /// Pixel noise (standard deviation, seeded by --seed) added to the landmarks' image
        /// positions, as a person clicking them would make (0: exact).
        #[arg(long, default_value_t = 0.0)]
        landmark_noise_px: f64,
    },
}

/// Arguments of `vibe-train calibrate`.
#[derive(clap::Args, Debug)]
struct CalibrateArgs {
    /// Landmarks CSV: `name,u,v,x,y` (map metres) or `name,u,v,px,py` (satellite pixels, needs
    /// --satellite-mpp).
    #[arg(long)]
    landmarks: std::path::PathBuf,
    /// Metres per satellite pixel (for the `px,py` form).
    #[arg(long)]
    satellite_mpp: Option<f64>,
    /// Satellite pixel of the map origin, `px,py`.
    #[arg(long, default_value = "0,0")]
    satellite_origin: String,
    /// Angle from the satellite image's +px axis to the map's +x axis, counter-clockwise, degrees.
    #[arg(long, default_value_t = 0.0)]
    satellite_rotation_deg: f64,
    /// Size of the camera's frames, `WxH` (e.g. 1920x1080).
    #[arg(long)]
    image_size: String,
    /// Where to write the camera TOML.
    #[arg(long)]
    out: std::path::PathBuf,
    /// Also name the image regions where N more landmarks would reduce the predicted ground
    /// error most (printed, and drawn on the --report-png map as green stars).
    #[arg(long, value_name = "N", default_value_t = 0)]
    suggest: usize,
    /// Where to draw the map PNG (landmarks, reprojections, expected ground error heat map).
    #[arg(long)]
    report_png: Option<std::path::PathBuf>,
    /// Seed of the RANSAC sampler.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

#[derive(Subcommand, Debug)]
enum BenchCommand {
    /// The calibration benchmark: synthetic cameras with known truth, then PETS09-S2L1.
    Calib {
        /// Synthetic scenes per condition.
        #[arg(long, default_value_t = 20)]
        scenes: usize,
        /// Seed of the synthetic scenes.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// PETS09-S2L1 gt.txt (default: the shared data folder's).
        #[arg(long)]
        pets_gt: Option<std::path::PathBuf>,
    },
    /// Simulator throughput: agent-steps per second with full 64-beam observations, on the
    /// built-in roundabout's expert traffic (overlaid runs for more agents).
    Sim {
        /// Controlled agents per scene, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "10,50")]
        agents: Vec<usize>,
        /// Thread counts, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// Environments in the batch (enough that two threads stay balanced).
        #[arg(long, default_value_t = 16)]
        envs: usize,
        /// Steps per environment.
        #[arg(long, default_value_t = 300)]
        steps: usize,
        /// Seed of the expert traffic.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Doctor => match vibe_shared::doctor::print_report(&vibe_trainer::doctor::run_checks()) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::FAILURE,
            Err(e) => one_line(Err(e.into())),
        },
        Command::Calibrate(a) => one_line(calibrate(a)),
        Command::Prepare(a) => one_line(vibe_trainer::prepare::cli::run_prepare(&a)),
        Command::Vcam(a) => one_line(vibe_trainer::synth::vcam::run_cli(&a)),
        Command::Train(a) => one_line(vibe_trainer::learn::cli::run_train(&a)),
        Command::Export(a) => one_line(vibe_trainer::learn::cli::run_export(&a)),
        Command::Report(a) => one_line(vibe_trainer::report::run(&a)),
        Command::Eval(a) => one_line(vibe_trainer::eval::cli::run_eval(&a)),
        Command::Rollout(a) => one_line(vibe_trainer::eval::cli::run_rollout(&a)),
        Command::Appearance(a) => one_line(vibe_trainer::appearance::cli::run(&a)),
        Command::Scene(SceneCommand::ImportLanelet2(a)) => {
            one_line(vibe_trainer::prepare::cli::run_import_lanelet2(&a))
        }
        Command::Score(a) => one_line(vibe_trainer::score::run(&a)),
        Command::Scene(SceneCommand::Builtin {
            out,
            minutes,
            seed,
            cars_per_hour,
            pedestrians_per_hour,
            plot,
            landmark_noise_px,
        }) => {
            let traffic = vibe_trainer::synth::expert::ExpertConfig {
                seed,
                duration_s: minutes * 60.0,
                cars_per_hour,
                pedestrians_per_hour,
            };
            one_line(scene_builtin(&out, traffic, plot.as_deref(), landmark_noise_px))
        }
        Command::Bench(BenchCommand::Calib { scenes, seed, pets_gt }) => one_line(
            vibe_trainer::calibrate::bench::run(scenes, seed, pets_gt.as_deref())
                .and_then(|t| Ok(vibe_shared::out!("{t}")?)),
        ),
        Command::Bench(BenchCommand::Sim { agents, threads, envs, steps, seed }) => one_line(
            vibe_trainer::sim::bench::run(&agents, &threads, envs, steps, seed)
                .and_then(|rows| Ok(vibe_shared::out!("{}", vibe_trainer::sim::bench::markdown(&rows))?)),
        ),
    }
}

fn calibrate(a: CalibrateArgs) -> anyhow::Result<()> {
    use anyhow::Context as _;
    use vibe_trainer::calibrate::{parse_image_size, run, CalibrateRequest};
    let satellite = match a.satellite_mpp {
        None => None,
        Some(mpp) => {
            let (px, py) = a.satellite_origin.split_once(',').context("--satellite-origin: expected px,py")?;
            let origin = (
                px.trim().parse::<f64>().context("--satellite-origin px")?,
                py.trim().parse::<f64>().context("--satellite-origin py")?,
            );
            Some(vibe_shared::formats::landmarks::SatelliteFrame {
                metres_per_pixel: mpp,
                origin_px: origin,
                rotation_rad: a.satellite_rotation_deg.to_radians(),
            })
        }
    };
    let req = CalibrateRequest {
        landmarks: a.landmarks,
        satellite,
        image: parse_image_size(&a.image_size)?,
        out: a.out,
        report_png: a.report_png,
        options: vibe_calib::SolveOptions { seed: a.seed, ..vibe_calib::SolveOptions::default() },
        suggest: a.suggest,
    };
    let out = run(&req)?;
    vibe_shared::out!("{}", out.table)?;
    vibe_shared::outln!("wrote {}", req.out.display())?;
    if let Some(p) = &req.report_png {
        vibe_shared::outln!("wrote {}", p.display())?;
    }
    Ok(())
}

fn scene_builtin(
    out: &std::path::Path,
    traffic: vibe_trainer::synth::expert::ExpertConfig,
    plot: Option<&std::path::Path>,
    landmark_noise_px: f64,
) -> anyhow::Result<()> {
    use vibe_trainer::synth::files;
    anyhow::ensure!(
        landmark_noise_px.is_finite() && landmark_noise_px >= 0.0,
        "--landmark-noise-px {landmark_noise_px}: must be a finite number >= 0"
    );
    let minutes = traffic.duration_s / 60.0;
    let started = std::time::Instant::now();
    let w = files::write_builtin(out, traffic)?;
    if landmark_noise_px > 0.0 {
        let path = out.join(files::LANDMARKS_FILE);
        let exact = vibe_shared::formats::landmarks::read_landmarks(&path)?;
        let mut rng = vibe_shared::rng::SplitMix64::new(traffic.seed ^ 0x1A2D_3A4C);
        let noisy: Vec<_> = exact
            .into_iter()
            .map(|mut l| {
                l.image.u += landmark_noise_px * rng.normal();
                l.image.v += landmark_noise_px * rng.normal();
                l
            })
            .collect();
        vibe_shared::formats::landmarks::write_landmarks(&path, &noisy)?;
        vibe_shared::outln!("landmarks given {landmark_noise_px} px of noise")?;
    }
    for p in &w.paths {
        vibe_shared::outln!("wrote {}", p.display())?;
    }
    let tracks: std::collections::BTreeSet<u32> = w.points.iter().map(|p| p.track_id).collect();
    vibe_shared::outln!(
        "{} landmarks; {minutes} min of traffic: {} tracks, {} rows, in {:.2} s",
        w.landmarks,
        tracks.len(),
        w.points.len(),
        started.elapsed().as_secs_f64()
    )?;
    vibe_shared::out!("{}", files::realism_table(&w.points))?;
    if let Some(p) = plot {
        vibe_shared::output::write_via_path(p, |tmp| files::realism_png(tmp, &w.points))?;
        vibe_shared::outln!("wrote {}", p.display())?;
    }
    Ok(())
}

/// Prints an error as one line (with its causes) and exits 1. A closed standard output
/// (`| head`) ends the command quietly.
fn one_line(r: anyhow::Result<()>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if matches!(e.downcast_ref(), Some(vibe_shared::output::StdoutError::Closed)) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
