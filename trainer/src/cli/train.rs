//! `vibe-train train`: the command-line face of [`crate::learn::train`].

use crate::learn::check::{closed_loop, TIMES_S};
use crate::learn::config::{Algorithm, TrainConfig, EXAMPLE};
use crate::learn::ppo::parse_device;
use crate::learn::train::{train, TrainRequest};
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
#[command(group(clap::ArgGroup::new("source").required(true).args(["run", "from_eval"])))]
pub struct ExportArgs {
    /// The training output folder (holds config.toml, layout.json and policy.ot).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// Weights to export (default: the run's policy.ot; e.g. checkpoint/policy.ot).
    #[arg(long, requires = "run")]
    pub weights: Option<PathBuf>,
    /// Instead of --run: export the winner of an evaluation made on validation windows
    /// (`vibe-train eval --test <validation.csv> --val <validation.csv> …`): among the learnt
    /// runs whose off-road rate is at most 10 %, the lowest goal-failure rate, ties broken by the
    /// joint JSD; its snapshot chosen on validation is what is exported.
    #[arg(long, value_name = "EVAL_JSON", conflicts_with = "run")]
    pub from_eval: Option<PathBuf>,
    /// Where to write the ONNX file (the sidecar goes beside it, .json).
    #[arg(long)]
    pub out: PathBuf,
}

/// Most off-road rate (per vehicle, on validation) a run may have to be exported by
/// `--from-eval`.
pub const EXPORT_MAX_OFFROAD: f64 = 0.10;

/// The winner of an evaluation on validation windows ([`ExportArgs::from_eval`]): its run folder
/// and snapshot, with one line per candidate saying how it placed.
pub fn winner_of_eval(path: &std::path::Path) -> Result<(PathBuf, PathBuf, Option<u64>, Vec<String>)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let eval: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not an eval.json", path.display()))?;
    let (test, val) = (eval["test"].as_str(), eval["validation"].as_str());
    anyhow::ensure!(
        test.is_some() && test == val,
        "{}: evaluated on {} with validation {}; the winner must be chosen on validation windows: run \
         vibe-train eval --test <validation.csv> --val <validation.csv> … and export from that",
        path.display(),
        test.unwrap_or("?"),
        val.unwrap_or("none")
    );
    let mean = |r: &serde_json::Value, k: &str| r["metrics"][k]["mean"].as_f64();
    let mut cands = Vec::new();
    let mut lines = Vec::new();
    for r in eval["runs"].as_array().into_iter().flatten() {
        let (Some(run), Some(policy)) = (r["run"].as_str(), r["policy"].as_str()) else { continue };
        if run.starts_with("builtin:") {
            continue;
        }
        let (goal, off, joint) = (mean(r, "goal_failure_rate"), mean(r, "offroad_rate"), mean(r, "jsd_joint"));
        let line = format!(
            "{run} (epoch {}): goal failure {}, off-road {}, joint JSD {}",
            r["selected_epoch"],
            goal.map_or("–".into(), |v| format!("{v:.3}")),
            off.map_or("–".into(), |v| format!("{v:.3}")),
            joint.map_or("–".into(), |v| format!("{v:.3}"))
        );
        match (goal, off, joint) {
            (Some(g), Some(o), Some(j)) if o <= EXPORT_MAX_OFFROAD => {
                cands.push((g, j, run, policy, r["selected_epoch"].as_u64(), lines.len()))
            }
            _ => {}
        }
        lines.push(line);
    }
    cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let Some(&(_, _, run, policy, epoch, k)) = cands.first() else {
        anyhow::bail!(
            "{}: no learnt run with a goal-failure rate and at most {:.0} % off-road",
            path.display(),
            100.0 * EXPORT_MAX_OFFROAD
        )
    };
    lines[k].push_str("  ← exported");
    Ok((PathBuf::from(run), PathBuf::from(policy), epoch, lines))
}

/// Run `vibe-train export`.
pub fn run_export(a: &ExportArgs) -> Result<()> {
    if let Some(eval) = &a.from_eval {
        let (run, weights, epoch, lines) = winner_of_eval(eval)?;
        vibe_shared::outln!("candidates on validation ({}):", eval.display())?;
        for l in &lines {
            vibe_shared::outln!("  {l}")?;
        }
        return export_run(&run, Some(&weights), epoch, &a.out);
    }
    let run = a.run.as_ref().context("--run or --from-eval")?;
    export_run(run, a.weights.as_deref(), None, &a.out)
}

/// Export `run`'s `weights` (default its policy.ot) to `out` with its sidecar, which gives the
/// weights' `epoch` when known (a snapshot's), else the run's epochs.
fn export_run(
    run: &std::path::Path,
    weights: Option<&std::path::Path>,
    epoch: Option<u64>,
    out: &std::path::Path,
) -> Result<()> {
    let cfg = TrainConfig::read(&run.join("config.toml"))?;
    let layout_path = run.join("layout.json");
    let text = std::fs::read_to_string(&layout_path).with_context(|| format!("reading {}", layout_path.display()))?;
    let layout: crate::sim::obs::ObsLayout =
        serde_json::from_str(&text).with_context(|| format!("{}: not a layout file", layout_path.display()))?;
    let mut policy = crate::learn::net::Policy::new(crate::learn::net::Shape::of(&layout), &cfg.net, tch::Device::Cpu);
    let weights = weights.map_or_else(|| run.join("policy.ot"), |w| w.to_path_buf());
    policy.vs.load(&weights).with_context(|| format!("loading {}", weights.display()))?;
    let summary: serde_json::Value = std::fs::read_to_string(run.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let alg = summary["algorithm"].as_str().unwrap_or("unknown");
    let seed = summary["seed"].as_u64().unwrap_or(0);
    let epochs = epoch.or(summary["epochs"].as_u64()).unwrap_or(0) as usize;
    let routes = crate::sim::routes::Routes::of_run(run, &layout)?;
    let from = crate::learn::export::Provenance { algorithm: alg, seed, epochs };
    crate::learn::export::write(&policy, &layout, &routes, cfg.sim.rules(), out, from)?;
    vibe_shared::outln!(
        "wrote {} and {} (from {})",
        out.display(),
        out.with_extension("json").display(),
        weights.display()
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval_json(test: &str, runs: &[(&str, f64, f64, f64)]) -> String {
        let runs: Vec<serde_json::Value> = runs
            .iter()
            .map(|&(run, goal, off, joint)| {
                serde_json::json!({
                    "run": run, "policy": format!("{run}/snapshots/p.ot"), "selected_epoch": 10,
                    "metrics": {
                        "goal_failure_rate": {"mean": goal}, "offroad_rate": {"mean": off}, "jsd_joint": {"mean": joint}
                    }
                })
            })
            .collect();
        serde_json::json!({"test": test, "validation": "val.csv", "runs": runs}).to_string()
    }

    /// The export's winner: the lowest validation goal failure among runs at most 10 % off the
    /// road, ties to the lower joint JSD, baselines never; refused when not made on validation.
    #[test]
    fn the_winner_is_chosen_on_validation_by_goal_failure_within_the_off_road_bound() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("eval.json");
        let runs = [
            ("runs/bc", 0.2, 0.0, 0.15),
            ("runs/gail", 0.1, 0.0, 0.20),
            ("runs/ps-gail", 0.1, 0.0, 0.13),
            ("runs/off", 0.0, 0.5, 0.10),
            ("builtin:linear", 0.0, 0.0, 0.30),
        ];
        std::fs::write(&path, eval_json("val.csv", &runs)).unwrap();
        let (run, weights, epoch, lines) = winner_of_eval(&path).unwrap();
        assert_eq!(epoch, Some(10));
        assert_eq!(run, PathBuf::from("runs/ps-gail"));
        assert_eq!(weights, PathBuf::from("runs/ps-gail/snapshots/p.ot"));
        assert_eq!(lines.len(), 4, "{lines:?}");
        assert!(lines[2].ends_with("← exported"), "{lines:?}");
        std::fs::write(&path, eval_json("test.csv", &runs)).unwrap();
        let e = winner_of_eval(&path).unwrap_err().to_string();
        assert!(e.contains("validation windows"), "{e}");
        std::fs::write(&path, eval_json("val.csv", &[("runs/off", 0.0, 0.5, 0.1)])).unwrap();
        assert!(winner_of_eval(&path).unwrap_err().to_string().contains("off-road"));
        // not JSON, or JSON of another shape: an error naming the file
        for text in ["", "{", "[1, 2]", r#"{"test": 3, "validation": 3, "runs": 7}"#] {
            std::fs::write(&path, text).unwrap();
            let e = winner_of_eval(&path).unwrap_err().to_string();
            assert!(e.contains("eval.json"), "{text}: {e}");
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// Whatever an eval.json holds, the winner's choice answers or errs; it never panics.
        #[test]
        fn any_eval_json_never_panics(
            runs in proptest::collection::vec(
                ("[a-z:/]{0,12}", proptest::option::of(-1.0f64..2.0), proptest::option::of(-1.0f64..2.0), proptest::option::of(proptest::num::f64::ANY)),
                0..6,
            ),
            same in proptest::bool::ANY,
        ) {
            let runs: Vec<serde_json::Value> = runs
                .iter()
                .map(|(run, g, o, j)| serde_json::json!({
                    "run": run, "policy": "p.ot",
                    "metrics": {"goal_failure_rate": {"mean": g}, "offroad_rate": {"mean": o}, "jsd_joint": {"mean": j.filter(|v| v.is_finite())}}
                }))
                .collect();
            let text = serde_json::json!({"test": "v.csv", "validation": if same { "v.csv" } else { "t.csv" }, "runs": runs}).to_string();
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("eval.json");
            std::fs::write(&path, text).unwrap();
            let _ = winner_of_eval(&path);
        }
    }
}
