//! `vibe-train eval` and `vibe-train rollout`: the command-line faces of [`super::protocol`].
//!
//! A `--run` / `--policy` is a `vibe-train train` output folder (its `config.toml`,
//! `layout.json`, `policy.ot`, `snapshots/`, `summary.json`), a `.ot` weights file inside one
//! (`RUN/policy.ot`, `RUN/snapshots/policy_eNNNNN.ot`), or one of the built-in baselines
//! `builtin:expert` (replays the recording), `builtin:zero` (never moves), `builtin:cv` (keeps its
//! entry velocity) and `builtin:linear` (straight to its recorded end at its mean speed).
//!
//! `eval` writes `eval.json` ([`EvalReport`], schema version 1), `eval.md` ([`markdown`]: one row
//! per run, one per algorithm with several runs, and the real-data floor; cells `mean ± std`)
//! and `rollouts/rNN-<algorithm>-s<seed>[-eEPOCH]_wWWW[_sS].csv`, every simulated window. A run's
//! statistics are over its windows × evaluation seeds; an algorithm's pool every run of it (its
//! training seeds) too. `--seeds` draws each action from the policy's Gaussian (seeded per
//! window and seed); without it the mean action is used and a run is evaluated once per window.

use super::metrics::{compare, metric_infos, samples};
use super::protocol::{
    simulate, stats, write_rollout, AfterGoal, DriverSpec, Split, Stat, WindowResult, DEFAULT_WINDOW,
};
use crate::learn::config::{SimSection, TrainConfig};
use crate::sim::obs::ObsLayout;
use crate::sim::record::Recording;
use crate::sim::world::{Env, SceneIndex, SimConfig};
use anyhow::{Context, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use vibe_shared::formats::scene::{read_scene, Scene};
use vibe_shared::formats::trajectory::read_trajectories;
use vibe_shared::output::write_atomic;

/// Evaluate trained policies on held-out windows against the data.
#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// The scene map (GeoJSON).
    #[arg(long)]
    pub scene: PathBuf,
    /// Held-out test trajectories (e.g. `test.csv` from `vibe-train prepare`).
    #[arg(long)]
    pub test: PathBuf,
    /// Validation trajectories: pick each run's best snapshot by the joint velocity-occupancy JSD.
    #[arg(long)]
    pub val: Option<PathBuf>,
    /// A training output folder, a .ot inside one, or builtin:expert / builtin:zero / builtin:cv /
    /// builtin:linear (repeatable).
    #[arg(long = "run", required = true)]
    pub runs: Vec<String>,
    /// Evaluation seeds: actions are drawn from each policy's Gaussian with each seed (default:
    /// the deterministic mean action, one pass).
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Window length, steps (frames); a shorter recording gives one window of all its frames.
    #[arg(long, default_value_t = DEFAULT_WINDOW)]
    pub window: usize,
    /// Model selection looks at most at this many snapshots, evenly spread, the last always
    /// included (0: all).
    #[arg(long, default_value_t = 0)]
    pub max_snapshots: usize,
    /// A driven vehicle that reaches its goal before its recording ends: leaves the scene there
    /// (as the recorded car leaves the view, and as in training), or stays, driven beyond its
    /// route until its recorded last frame (the protocol before 2026-12-23).
    #[arg(long, value_enum, default_value_t = AfterGoal::Leave)]
    pub after_goal: AfterGoal,
    /// Output folder: eval.json, eval.md, rollouts/ (an earlier evaluation's rollouts/ there is replaced).
    #[arg(long)]
    pub out: PathBuf,
}

/// Simulate one recorded window with a policy and write the rollout.
#[derive(clap::Args, Debug)]
pub struct RolloutArgs {
    /// The scene map (GeoJSON).
    #[arg(long)]
    pub scene: PathBuf,
    /// The window: trajectory CSV (every vehicle enters at its first row, leaves after its last
    /// or at its goal: see --after-goal).
    #[arg(long)]
    pub window: PathBuf,
    /// A training output folder, a .ot inside one, or builtin:expert / builtin:zero / builtin:cv /
    /// builtin:linear.
    #[arg(long)]
    pub policy: String,
    /// Draw actions from the policy's Gaussian with this seed (default: the mean action).
    #[arg(long)]
    pub seed: Option<u64>,
    /// A driven vehicle that reaches its goal before its recording ends leaves the scene there,
    /// or stays until its recorded last frame (as `vibe-train eval --after-goal`).
    #[arg(long, value_enum, default_value_t = AfterGoal::Leave)]
    pub after_goal: AfterGoal,
    /// Where to write the simulated trajectories (CSV, same columns plus controlled,
    /// window_start, policy).
    #[arg(long)]
    pub out: PathBuf,
}

/// A resolved `--run` / `--policy`.
#[derive(Debug, Clone)]
pub struct RunSource {
    /// What was given.
    pub given: String,
    /// Algorithm name (summary.json or checkpoint/state.json; "expert" / "zero" for baselines).
    pub algorithm: String,
    /// Training seed, if known.
    pub seed: Option<u64>,
    /// The simulator settings (the run's `[sim]` section; defaults for baselines).
    pub sim: SimSection,
    /// The network and layout (`None` for baselines).
    pub net: Option<(crate::learn::net::NetConfig, ObsLayout)>,
    /// The weights asked for (final policy or the given file).
    pub weights: Option<PathBuf>,
    /// Checkpoint snapshots `(epoch, path)`, sorted by epoch (only when a folder was given).
    pub snapshots: Vec<(usize, PathBuf)>,
    /// Epochs of the final policy (summary.json), if known.
    pub epochs: Option<usize>,
    /// The routes of its observations (`routes.json`; none for baselines and layout version 1).
    pub routes: Arc<crate::sim::routes::Routes>,
}

impl RunSource {
    /// Resolve a folder, weights file or builtin name; errors name the file.
    pub fn resolve(given: &str) -> Result<Self> {
        let baseline = |algorithm: &str| RunSource {
            given: given.into(),
            algorithm: algorithm.into(),
            seed: None,
            sim: SimSection::default(),
            net: None,
            weights: None,
            snapshots: Vec::new(),
            epochs: None,
            routes: Arc::new(crate::sim::routes::Routes::none()),
        };
        match given {
            "builtin:expert" => return Ok(baseline("expert")),
            "builtin:zero" => return Ok(baseline("zero")),
            "builtin:cv" => return Ok(baseline("cv")),
            "builtin:linear" => return Ok(baseline("linear")),
            _ => {}
        }
        let path = PathBuf::from(given);
        if path.extension().is_some_and(|e| e == "onnx") {
            anyhow::bail!(
                "{given}: ONNX policies are for simulators; give the run folder or its .ot weights (the trainer runs \
                 policies with libtorch)"
            );
        }
        let (dir, weights, folder) = if path.is_dir() {
            (path.clone(), path.join("policy.ot"), true)
        } else if path.is_file() {
            let parent = path.parent().map(Path::to_path_buf).unwrap_or_default();
            let dir = match parent.file_name().and_then(|n| n.to_str()) {
                Some("snapshots") | Some("checkpoint") => parent.parent().map(Path::to_path_buf).unwrap_or_default(),
                _ => parent,
            };
            (dir, path.clone(), false)
        } else {
            anyhow::bail!("{given}: no such run folder or weights file");
        };
        let mut cfg = TrainConfig::read(&dir.join("config.toml"))?;
        let layout_path = dir.join("layout.json");
        let text =
            std::fs::read_to_string(&layout_path).map_err(|e| anyhow::anyhow!("{}: {e}", layout_path.display()))?;
        let layout: ObsLayout = serde_json::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: not an observation layout: {e}", layout_path.display()))?;
        // a run from before the route waypoints (layout version 1) is simulated without them
        cfg.sim.route = !layout.route_ahead_m.is_empty();
        cfg.sim.motion = layout.motion;
        let routes = Arc::new(crate::sim::routes::Routes::of_run(&dir, &layout)?);
        let json = |p: PathBuf| -> serde_json::Value {
            std::fs::read_to_string(p).ok().and_then(|t| serde_json::from_str(&t).ok()).unwrap_or_default()
        };
        let summary = json(dir.join("summary.json"));
        let state = json(dir.join("checkpoint").join("state.json"));
        let algorithm = summary["algorithm"].as_str().or(state["algorithm"].as_str()).unwrap_or("unknown").to_string();
        let seed = summary["seed"].as_u64().or(state["seed"].as_u64());
        let epochs = summary["epochs"].as_u64().or(state["epoch"].as_u64()).map(|e| e as usize);
        let mut snapshots = Vec::new();
        if folder {
            if let Ok(rd) = std::fs::read_dir(dir.join("snapshots")) {
                for e in rd.flatten() {
                    let name = e.file_name().to_string_lossy().to_string();
                    if let Some(n) = name.strip_prefix("policy_e").and_then(|r| r.strip_suffix(".ot")) {
                        if let Ok(epoch) = n.parse::<usize>() {
                            snapshots.push((epoch, e.path()));
                        }
                    }
                }
            }
            snapshots.sort();
        }
        anyhow::ensure!(
            weights.is_file() || !snapshots.is_empty(),
            "{}: no policy weights (policy.ot) in this run folder",
            weights.display()
        );
        Ok(RunSource {
            given: given.into(),
            algorithm,
            seed,
            sim: cfg.sim,
            net: Some((cfg.net, layout)),
            weights: weights.is_file().then_some(weights),
            snapshots,
            epochs,
            routes,
        })
    }

    /// The driver for given weights (ignored for baselines).
    pub fn spec(&self, weights: Option<&Path>, label: &str) -> Result<DriverSpec> {
        Ok(match (self.algorithm.as_str(), &self.net) {
            ("expert", None) => DriverSpec::Expert,
            ("zero", None) => DriverSpec::Zero,
            ("cv", None) => DriverSpec::ConstantVelocity,
            ("linear", None) => DriverSpec::Linear,
            (_, Some((net, layout))) => DriverSpec::Policy {
                weights: weights
                    .map(Path::to_path_buf)
                    .or_else(|| self.weights.clone())
                    .with_context(|| format!("{}: no weights", self.given))?,
                net: *net,
                layout: layout.clone(),
                routes: self.routes.clone(),
                label: label.into(),
            },
            _ => anyhow::bail!("{}: not a run", self.given),
        })
    }

    /// A short name: algorithm and seed.
    pub fn name(&self) -> String {
        match self.seed {
            Some(s) => format!("{}-s{s}", self.algorithm),
            None => self.algorithm.clone(),
        }
    }

    /// The simulator settings for evaluation (collisions never end an episode).
    pub fn sim_config(&self) -> SimConfig {
        SimConfig { end_on_collision: false, ..self.sim.sim_config() }
    }
}

fn read_scene_index(path: &Path, sim: &SimSection) -> Result<(Scene, Arc<SceneIndex>)> {
    let scene = read_scene(path)?;
    let index = sim
        .scene_index(scene.clone())
        .with_context(|| format!("{}: the scene has no finite extent", path.display()))?;
    Ok((scene, Arc::new(index)))
}

fn recording(path: &Path, scene: &SceneIndex) -> Result<Arc<Recording>> {
    let table = read_trajectories(path)?;
    let points: Vec<_> = table.points().copied().collect();
    Ok(Arc::new(
        Recording::with_checks(&points, Default::default(), Some((&scene.grid, scene.offroad_tolerance_m)))
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?,
    ))
}

/// Scenes indexed per LiDAR setting (runs may differ in beams and range).
struct Scenes {
    scene: Scene,
    cache: Vec<((usize, u64, u64), Arc<SceneIndex>)>,
}

impl Scenes {
    fn get(&mut self, sim: &SimSection) -> Result<Arc<SceneIndex>> {
        let key = (sim.beams, sim.range_m.to_bits(), sim.offroad_tolerance_m.to_bits());
        if let Some((_, s)) = self.cache.iter().find(|(k, _)| *k == key) {
            return Ok(s.clone());
        }
        let s = Arc::new(
            sim.scene_index(self.scene.clone()).context("the scene cannot be indexed with this LiDAR setting")?,
        );
        self.cache.push((key, s.clone()));
        Ok(s)
    }
}

fn check_layout(spec: &DriverSpec, scene: &Arc<SceneIndex>, rec: &Arc<Recording>, cfg: SimConfig) -> Result<()> {
    let probe = Env::new(scene.clone(), rec.clone(), cfg, 1);
    spec.check_layout(probe.layout())
}

/// One candidate of model selection.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    /// Its epoch.
    pub epoch: usize,
    /// Its weights.
    pub path: String,
    /// Mean joint velocity-occupancy JSD over the validation windows (the selection metric).
    pub jsd_joint: Option<f64>,
    /// Mean speed JSD over the validation windows (for training curves).
    pub jsd_speed: Option<f64>,
    /// Mean occupancy JSD over the validation windows (for training curves).
    pub jsd_occupancy: Option<f64>,
}

/// Model selection of one run.
#[derive(Debug, Clone, Serialize)]
pub struct Selection {
    /// "validation".
    pub split: &'static str,
    /// "jsd_joint".
    pub metric: &'static str,
    /// Every snapshot scored.
    pub candidates: Vec<Candidate>,
}

/// One run's results in eval.json.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    /// The run folder (or builtin name).
    pub run: String,
    /// Algorithm.
    pub algorithm: String,
    /// Training seed.
    pub seed: Option<u64>,
    /// The weights evaluated on the test windows (or the builtin name).
    pub policy: String,
    /// The epoch of the chosen snapshot (`None`: the final policy.ot).
    pub selected_epoch: Option<usize>,
    /// Model selection (`None` without --val or snapshots).
    pub selection: Option<Selection>,
    /// Statistics over windows × seeds.
    pub metrics: BTreeMap<String, Stat>,
    /// Every window and seed.
    pub per_window: Vec<WindowResult>,
}

/// Runs pooled by algorithm.
#[derive(Debug, Clone, Serialize)]
pub struct AlgorithmResult {
    /// Algorithm.
    pub algorithm: String,
    /// Runs pooled.
    pub runs: usize,
    /// Their training seeds.
    pub seeds: Vec<u64>,
    /// Statistics over every window × seed × run.
    pub metrics: BTreeMap<String, Stat>,
}

/// The real-data floor in eval.json.
#[derive(Debug, Clone, Serialize)]
pub struct Floor {
    /// "alternate-windows" or "window-halves".
    pub method: &'static str,
    /// Comparisons averaged.
    pub pairs: usize,
    /// Statistics over the pairs.
    pub metrics: BTreeMap<String, Stat>,
}

/// eval.json.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// Schema version (1).
    pub version: u32,
    /// --scene.
    pub scene: String,
    /// --test.
    pub test: String,
    /// --val.
    pub validation: Option<String>,
    /// --window.
    pub window_steps: usize,
    /// --after-goal.
    pub after_goal: AfterGoal,
    /// Frame interval of the test data, s.
    pub dt_s: f64,
    /// --seeds.
    pub eval_seeds: Vec<u64>,
    /// The test windows.
    pub windows: Vec<super::protocol::Window>,
    /// Every metric, in table order.
    pub metrics: Vec<super::metrics::MetricInfo>,
    /// The real-data floor.
    pub floor: Floor,
    /// One per --run.
    pub runs: Vec<RunResult>,
    /// Runs pooled by algorithm.
    pub algorithms: Vec<AlgorithmResult>,
}

/// Evaluate every run: model selection on the validation split (when given), then the test
/// windows; the report as returned and written to `out/eval.json` and `out/eval.md`.
pub fn evaluate(a: &EvalArgs) -> Result<EvalReport> {
    anyhow::ensure!(a.window >= 2, "--window {}: a window needs at least 2 steps", a.window);
    let base_sim = SimSection::default();
    let (scene, base) = read_scene_index(&a.scene, &base_sim)?;
    let mut scenes = Scenes {
        scene,
        cache: vec![(
            (base_sim.beams, base_sim.range_m.to_bits(), base_sim.offroad_tolerance_m.to_bits()),
            base.clone(),
        )],
    };
    let sources: Vec<RunSource> = a.runs.iter().map(|r| RunSource::resolve(r)).collect::<Result<_>>()?;
    let test = Split::new(base.clone(), recording(&a.test, &base)?, a.window);
    let val = match &a.val {
        Some(p) => Some(Split::new(base.clone(), recording(p, &base)?, a.window)),
        None => None,
    };
    let seeds: Vec<Option<u64>> =
        if a.seeds.is_empty() { vec![None] } else { a.seeds.iter().map(|&s| Some(s)).collect() };
    let roll_dir = a.out.join("rollouts");
    // an evaluation in a used folder: no rollout of an earlier one may stand beside this one's
    if roll_dir.is_dir() {
        std::fs::remove_dir_all(&roll_dir).with_context(|| format!("clearing {}", roll_dir.display()))?;
    }
    std::fs::create_dir_all(&roll_dir).with_context(|| format!("creating {}", roll_dir.display()))?;
    tch::set_num_threads(1);
    let mut runs = Vec::new();
    for (i, src) in sources.iter().enumerate() {
        let cfg = src.sim_config();
        let sim_scene = scenes.get(&src.sim)?;
        let mut selected: Option<(usize, PathBuf)> = None;
        let mut selection = None;
        if let (Some(val), false) = (&val, src.snapshots.is_empty()) {
            let mut snaps = src.snapshots.clone();
            if a.max_snapshots > 0 && snaps.len() > a.max_snapshots {
                let n = snaps.len();
                let keep: Vec<usize> = (0..a.max_snapshots)
                    .map(|k| (n - 1) - (a.max_snapshots - 1 - k) * (n - 1) / (a.max_snapshots - 1).max(1))
                    .collect();
                snaps = keep.into_iter().map(|k| snaps[k].clone()).collect();
                snaps.dedup();
            }
            let mut candidates = Vec::new();
            for (epoch, path) in &snaps {
                let spec = src.spec(Some(path), &format!("{}-e{epoch:05}", src.name()))?;
                check_layout(&spec, &sim_scene, &val.rec, cfg)?;
                let r = val.evaluate(&sim_scene, &spec, cfg, a.after_goal, &[None], None)?;
                let mean = |k: &str| Stat::of(r.iter().map(|w| w.metrics.get(k).copied().flatten())).mean;
                let s = Stat { mean: mean("jsd_joint"), std: None, n: r.len() };
                candidates.push(Candidate {
                    epoch: *epoch,
                    path: path.display().to_string(),
                    jsd_joint: s.mean,
                    jsd_speed: mean("jsd_speed"),
                    jsd_occupancy: mean("jsd_occupancy"),
                });
                eprintln!(
                    "{}: snapshot epoch {epoch}: validation JSD vel-occ {:.4}",
                    src.name(),
                    s.mean.unwrap_or(f64::NAN)
                );
            }
            let best = candidates
                .iter()
                .filter(|c| c.jsd_joint.is_some())
                .min_by(|x, y| x.jsd_joint.unwrap_or(f64::INFINITY).total_cmp(&y.jsd_joint.unwrap_or(f64::INFINITY)));
            if let Some(b) = best {
                selected = Some((b.epoch, PathBuf::from(&b.path)));
            }
            selection = Some(Selection { split: "validation", metric: "jsd_joint", candidates });
        }
        let label = match &selected {
            Some((e, _)) => format!("{}-e{e:05}", src.name()),
            None => src.name(),
        };
        let spec = src.spec(selected.as_ref().map(|s| s.1.as_path()), &label)?;
        check_layout(&spec, &sim_scene, &test.rec, cfg)?;
        let prefix = format!("r{i:02}-{label}").replace(['/', ' ', '\\'], "_");
        let per_window = test.evaluate(&sim_scene, &spec, cfg, a.after_goal, &seeds, Some((&roll_dir, &prefix)))?;
        let per_window: Vec<WindowResult> = per_window
            .into_iter()
            .map(|mut w| {
                w.rollout_csv = w.rollout_csv.map(|n| format!("rollouts/{n}"));
                w
            })
            .collect();
        let metrics = stats(per_window.iter().map(|w| &w.metrics));
        let policy = match &spec {
            DriverSpec::Policy { weights, .. } => weights.display().to_string(),
            _ => src.given.clone(),
        };
        eprintln!(
            "{label}: JSD speed {:.4}, occupancy {:.4}, vel-occ {:.4}, realism {:.4} over {} window(s)",
            metrics["jsd_speed"].mean.unwrap_or(f64::NAN),
            metrics["jsd_occupancy"].mean.unwrap_or(f64::NAN),
            metrics["jsd_joint"].mean.unwrap_or(f64::NAN),
            metrics["realism"].mean.unwrap_or(f64::NAN),
            test.windows.len()
        );
        runs.push(RunResult {
            run: src.given.clone(),
            algorithm: src.algorithm.clone(),
            seed: src.seed,
            policy,
            selected_epoch: selected.map(|s| s.0),
            selection,
            metrics,
            per_window,
        });
    }
    let (method, pairs) = test.floor();
    let floor = Floor { method, pairs: pairs.len(), metrics: stats(pairs.iter()) };
    let mut algorithms: Vec<AlgorithmResult> = Vec::new();
    for r in &runs {
        if algorithms.iter().any(|x| x.algorithm == r.algorithm) {
            continue;
        }
        let same: Vec<&RunResult> = runs.iter().filter(|x| x.algorithm == r.algorithm).collect();
        algorithms.push(AlgorithmResult {
            algorithm: r.algorithm.clone(),
            runs: same.len(),
            seeds: same.iter().filter_map(|x| x.seed).collect(),
            metrics: stats(same.iter().flat_map(|x| x.per_window.iter().map(|w| &w.metrics))),
        });
    }
    let report = EvalReport {
        version: 1,
        scene: a.scene.display().to_string(),
        test: a.test.display().to_string(),
        validation: a.val.as_ref().map(|p| p.display().to_string()),
        window_steps: a.window,
        after_goal: a.after_goal,
        dt_s: test.rec.dt,
        eval_seeds: a.seeds.clone(),
        windows: test.windows.clone(),
        metrics: metric_infos(),
        floor,
        runs,
        algorithms,
    };
    let json_path = a.out.join("eval.json");
    write_atomic(&json_path, serde_json::to_string_pretty(&report)?.as_bytes())?;
    let md_path = a.out.join("eval.md");
    write_atomic(&md_path, markdown(&report).as_bytes())?;
    Ok(report)
}

fn cell(s: Option<&Stat>) -> String {
    match s {
        Some(Stat { mean: Some(m), std: Some(d), .. }) => format!("{m:.3} ± {d:.3}"),
        _ => "–".into(),
    }
}

/// The Markdown table of a report: one row per run, one per algorithm (pooled), and the floor.
pub fn markdown(r: &EvalReport) -> String {
    let infos = &r.metrics;
    let mut out = format!(
        "Evaluation on {} ({} window(s) of {} steps, dt {:.4} s{}, {}); mean ± std over windows{}.\n\n",
        r.test,
        r.windows.len(),
        r.windows.first().map_or(0, |w| w.steps),
        r.dt_s,
        if r.eval_seeds.is_empty() { ", mean actions".to_string() } else { format!(", seeds {:?}", r.eval_seeds) },
        match r.after_goal {
            AfterGoal::Leave => "driven vehicles leave at their goal",
            AfterGoal::Stay => "driven vehicles stay until their recorded last frame (--after-goal stay)",
        },
        if r.eval_seeds.is_empty() { "" } else { " and seeds" }
    );
    out.push_str("| run | epoch |");
    for m in infos {
        let _ = write!(out, " {} |", m.label);
    }
    out.push_str("\n|---|---|");
    out.push_str(&"---|".repeat(infos.len()));
    out.push('\n');
    let row = |out: &mut String, name: &str, epoch: String, ms: &BTreeMap<String, Stat>| {
        let _ = write!(out, "| {name} | {epoch} |");
        for m in infos {
            let _ = write!(out, " {} |", cell(ms.get(m.key)));
        }
        out.push('\n');
    };
    for run in &r.runs {
        let name = match run.seed {
            Some(s) => format!("{} seed {s}", run.algorithm),
            None => run.algorithm.clone(),
        };
        row(&mut out, &name, run.selected_epoch.map_or("final".into(), |e| e.to_string()), &run.metrics);
    }
    if r.algorithms.iter().any(|a| a.runs > 1) {
        for a in r.algorithms.iter().filter(|a| a.runs > 1) {
            row(&mut out, &format!("**{}** ({} runs)", a.algorithm, a.runs), "–".into(), &a.metrics);
        }
    }
    row(
        &mut out,
        &format!("*real-data floor* ({}, {} pairs)", r.floor.method, r.floor.pairs),
        "–".into(),
        &r.floor.metrics,
    );
    out.push_str(
        "\nJSD: Jensen–Shannon divergence (log 2, 0 = the data's distribution, 1 = disjoint) of fixed-grid KDEs; \
         realism: Σ w·(1 − JSD) with WOSAC's weights (1 = the data); rates per driven vehicle. The floor compares \
         two disjoint halves of the data; no policy can be expected to beat it.\n",
    );
    out
}

/// Run `vibe-train eval`.
pub fn run_eval(a: &EvalArgs) -> Result<()> {
    let report = evaluate(a)?;
    vibe_shared::out!("{}", markdown(&report))?;
    vibe_shared::outln!("wrote {} and {}", a.out.join("eval.json").display(), a.out.join("eval.md").display())?;
    Ok(())
}

/// Run `vibe-train rollout`.
pub fn run_rollout(a: &RolloutArgs) -> Result<()> {
    let src = RunSource::resolve(&a.policy)?;
    let (_, scene) = read_scene_index(&a.scene, &src.sim)?;
    let rec = recording(&a.window, &scene)?;
    let cfg = src.sim_config();
    let label = src.name();
    let spec = src.spec(None, &label)?;
    check_layout(&spec, &scene, &rec, cfg)?;
    tch::set_num_threads(1);
    let mut driver = spec.build(a.seed)?;
    let rolled = simulate(&scene, &rec, cfg, a.after_goal, rec.first_frame, rec.frames(), driver.as_mut())
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.window.display()))?;
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_rollout(&a.out, &rolled, rec.first_frame, &label)?;
    let data = samples(&super::protocol::data_points(&rec, rec.first_frame, rec.frames()), &scene, rec.dt);
    let sim = samples(&rolled.points, &scene, rec.dt);
    let m = compare(&data, &sim, &super::metrics::Grids::of(&scene));
    let f = |k: &str| m.get(k).copied().flatten().unwrap_or(f64::NAN);
    vibe_shared::outln!(
        "{label}: {} frames from {}, {} vehicles driven; JSD speed {:.4}, occupancy {:.4}, vel-occ {:.4}; \
         collision rate {:.3}, off-road rate {:.3}, goal failures {} of {}",
        rec.frames(),
        rec.first_frame,
        rolled.driven,
        f("jsd_speed"),
        f("jsd_occupancy"),
        f("jsd_joint"),
        f("collision_rate"),
        f("offroad_rate"),
        rolled.failed,
        rolled.finished
    )?;
    let rate = |n: usize, of: usize| if of == 0 { f64::NAN } else { n as f64 / of as f64 };
    vibe_shared::outln!(
        "data: collision rate {:.3}, off-road rate {:.3}; {} vehicle(s) start off-road (beyond {} m) and are simulated \
         from there",
        rate(data.vehicles_collided, data.vehicles),
        rate(data.vehicles_offroad, data.vehicles),
        rec.starts_off_road.len(),
        scene.offroad_tolerance_m
    )?;
    vibe_shared::outln!("wrote {}", a.out.display())?;
    Ok(())
}
