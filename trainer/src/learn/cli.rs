//! `vibe-train train`: the command-line face of [`super::train`].

use super::check::{closed_loop, TIMES_S};
use super::config::{Algorithm, TrainConfig, EXAMPLE};
use super::ppo::parse_device;
use super::train::{train, TrainRequest};
use crate::sim::record::Recording;
use crate::sim::world::SceneIndex;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use vibe_shared::formats::scene::read_scene;
use vibe_shared::formats::trajectory::read_trajectories;

/// Train a driving policy from trajectories in a scene.
#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Print a commented configuration with every default and exit.
    #[arg(long)]
    pub example_config: bool,
    /// The algorithm.
    #[arg(long, value_enum, default_value = "horizon-gail")]
    pub algo: Algorithm,
    /// The scene map (GeoJSON, e.g. from `vibe-train scene builtin` or `scene import-lanelet2`).
    #[arg(long, required_unless_present = "example_config")]
    pub scene: Option<PathBuf>,
    /// Training trajectories (INTERACTION-format CSV, e.g. `train.csv` from `vibe-train prepare`).
    #[arg(long, required_unless_present = "example_config")]
    pub train: Option<PathBuf>,
    /// Validation trajectories for the closed-loop check (default: the training ones).
    #[arg(long)]
    pub val: Option<PathBuf>,
    /// Output folder (metrics.jsonl, checkpoint/, policy.ot, summary.json).
    #[arg(long, required_unless_present = "example_config")]
    pub out: Option<PathBuf>,
    /// Configuration TOML (see --example-config); flags below override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Epochs (default from the configuration: 5000, the paper's budget).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Start the policy from an earlier run's final weights (e.g. a BC run's folder) instead of
    /// the configuration's BC pretraining (`[ppo] bc_pretrain_epochs`); the run must come from the
    /// same scene, training split and network. Lets GAIL, PS-GAIL and Horizon GAIL share one BC run.
    #[arg(long, value_name = "RUN", conflicts_with = "resume")]
    pub init_from: Option<PathBuf>,
}

fn recording(path: &Path, scene: &SceneIndex) -> Result<Recording> {
    let table = read_trajectories(path)?;
    let points: Vec<_> = table.points().copied().collect();
    Recording::with_checks(&points, Default::default(), Some((&scene.grid, scene.offroad_tolerance_m)))
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Run the command.
pub fn run_train(a: &TrainArgs) -> Result<()> {
    if a.example_config {
        vibe_shared::out!("{EXAMPLE}")?;
        return Ok(());
    }
    let (Some(scene_path), Some(train_path), Some(out)) = (&a.scene, &a.train, &a.out) else {
        anyhow::bail!("--scene, --train and --out are required");
    };
    let mut cfg = match &a.config {
        Some(p) => TrainConfig::read(p)?,
        None => TrainConfig::default(),
    };
    if let Some(e) = a.epochs {
        cfg.run.epochs = e;
    }
    let device = parse_device(&a.device)?;
    let scene = read_scene(scene_path)?;
    let scene = Arc::new(
        cfg.sim
            .scene_index(scene)
            .with_context(|| format!("{}: the scene has no finite extent", scene_path.display()))?,
    );
    let train_rec = Arc::new(recording(train_path, &scene)?);
    let req = TrainRequest {
        algorithm: a.algo,
        seed: a.seed,
        scene: scene.clone(),
        train: train_rec.clone(),
        out: out.clone(),
        resume: a.resume,
        device,
        stop_after: None,
        progress: true,
        init_from: a.init_from.clone(),
    };
    let done = train(&cfg, &req)?;
    let val = match &a.val {
        Some(p) => Arc::new(recording(p, &scene)?),
        None => train_rec,
    };
    let check = closed_loop(&done.policy, &scene, &val, &done.routes, cfg.sim.sim_config(), 40)?;
    let summary = serde_json::json!({
        "algorithm": a.algo.name(),
        "seed": a.seed,
        "init_from": a.init_from.as_ref().map(|p| p.display().to_string()),
        "epochs": done.epochs,
        "interactions": done.interactions,
        "seconds_this_process": done.seconds,
        "interactions_per_second": done.interactions as f64 / done.seconds.max(1e-9),
        "closed_loop": check,
    });
    let path = out.join("summary.json");
    vibe_shared::output::write_atomic(&path, serde_json::to_string_pretty(&summary)?.as_bytes())?;
    vibe_shared::outln!(
        "{}: {} epochs, {} interactions in {:.1} s ({:.0}/s)",
        a.algo.name(),
        done.epochs,
        done.interactions,
        done.seconds,
        done.interactions as f64 / done.seconds.max(1e-9)
    )?;
    for (t, (n, mean, median)) in TIMES_S.iter().zip(&check.at) {
        vibe_shared::outln!(
            "closed loop after {t:>4.0} s: mean {mean:.2} m, median {median:.2} m from the expert ({n} tracks)"
        )?;
    }
    vibe_shared::outln!("collisions {} / goals {} of {} tracks", check.collisions, check.goals, check.tracks)?;
    vibe_shared::outln!("outputs in {}: metrics.jsonl, policy.ot, checkpoint/, summary.json", out.display())?;
    Ok(())
}

/// Export a trained policy (from a `vibe-train train` output folder) as ONNX with its sidecar.
#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    /// The training output folder (holds config.toml, layout.json and policy.ot).
    #[arg(long)]
    pub run: PathBuf,
    /// Weights to export (default: the run's policy.ot; e.g. checkpoint/policy.ot).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Where to write the ONNX file (the sidecar goes beside it, .json).
    #[arg(long)]
    pub out: PathBuf,
}

/// Run `vibe-train export`.
pub fn run_export(a: &ExportArgs) -> Result<()> {
    let cfg = TrainConfig::read(&a.run.join("config.toml"))?;
    let layout_path = a.run.join("layout.json");
    let text = std::fs::read_to_string(&layout_path).with_context(|| format!("reading {}", layout_path.display()))?;
    let layout: crate::sim::obs::ObsLayout =
        serde_json::from_str(&text).with_context(|| format!("{}: not a layout file", layout_path.display()))?;
    let mut policy = super::net::Policy::new(super::net::Shape::of(&layout), &cfg.net, tch::Device::Cpu);
    let weights = a.weights.clone().unwrap_or_else(|| a.run.join("policy.ot"));
    policy.vs.load(&weights).with_context(|| format!("loading {}", weights.display()))?;
    let summary: serde_json::Value = std::fs::read_to_string(a.run.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let alg = summary["algorithm"].as_str().unwrap_or("unknown");
    let seed = summary["seed"].as_u64().unwrap_or(0);
    let epochs = summary["epochs"].as_u64().unwrap_or(0) as usize;
    let routes = crate::sim::routes::Routes::of_run(&a.run, &layout)?;
    super::export::write(&policy, &layout, &routes, &a.out, alg, seed, epochs)?;
    vibe_shared::outln!("wrote {} and {}", a.out.display(), a.out.with_extension("json").display())?;
    Ok(())
}
