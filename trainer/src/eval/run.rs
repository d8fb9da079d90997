//! `vibe-train eval` as a library: [`evaluate`] an [`EvalRequest`] — model selection of each
//! run's snapshot on the validation split ([`Select`]), then the test windows of
//! [`super::protocol`] — into an [`EvalReport`] (written as `eval.json`, schema version 1, and
//! `eval.md`, [`markdown`]: one row per run, one per algorithm with several runs, and the
//! real-data floor; cells `mean ± std`), with `rollouts/rNN-<algorithm>-s<seed>[-eEPOCH]_wWWW[_sS].csv`,
//! every simulated window. A run's statistics are over its windows × evaluation seeds; an
//! algorithm's pool every run of it (its training seeds) too. With evaluation seeds each action
//! is drawn from the policy's Gaussian (seeded per window and seed); without, the mean action
//! is used and a run is evaluated once per window.
//!
//! A run is a `vibe-train train` output folder (its `config.toml`, `layout.json`, `policy.ot`,
//! `snapshots/`, `summary.json`), a `.ot` weights file inside one (`RUN/policy.ot`,
//! `RUN/snapshots/policy_eNNNNN.ot`), or one of the built-in baselines `builtin:expert` (replays
//! the recording), `builtin:zero` (never moves), `builtin:cv` (keeps its entry velocity) and
//! `builtin:linear` (straight to its recorded end at its mean speed): [`RunSource`].

use super::metrics::metric_infos;
use super::protocol::{stats, AfterGoal, DriverSpec, Split, Stat, WindowResult, DEFAULT_WINDOW};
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
use vibe_shared::output::write_atomic;
/// What [`evaluate`] evaluates (the library face of `vibe-train eval`'s arguments).
#[derive(Debug, Clone)]
pub struct EvalRequest {
    /// The scene map (GeoJSON).
    pub scene: PathBuf,
    /// Held-out test trajectories.
    pub test: PathBuf,
    /// Validation trajectories for model selection (none: each run's final weights).
    pub val: Option<PathBuf>,
    /// Runs: training output folders, `.ot` files inside one, or `builtin:…` baselines.
    pub runs: Vec<String>,
    /// Evaluation seeds (empty: the deterministic mean action, one pass).
    pub seeds: Vec<u64>,
    /// Window length, steps.
    pub window: usize,
    /// Model selection looks at most at this many snapshots, evenly spread (0: all).
    pub max_snapshots: usize,
    /// What a driven vehicle does at its goal.
    pub after_goal: AfterGoal,
    /// How each run's snapshot is chosen on the validation split.
    pub select: Select,
    /// Output folder.
    pub out: PathBuf,
}

impl EvalRequest {
    /// A request with the command's defaults: no validation split, mean actions, windows of
    /// [`DEFAULT_WINDOW`] steps, every snapshot, cars leave at their goal, selection by the
    /// targets.
    pub fn new(scene: PathBuf, test: PathBuf, runs: Vec<String>, out: PathBuf) -> Self {
        Self {
            scene,
            test,
            val: None,
            runs,
            seeds: Vec::new(),
            window: DEFAULT_WINDOW,
            max_snapshots: 0,
            after_goal: AfterGoal::Leave,
            select: Select::Targets,
            out,
        }
    }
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
        cfg.sim.pace = layout.pace;
        cfg.sim.path = layout.path;
        cfg.sim.path_priority = layout.path_priority;
        cfg.sim.shield = layout.shield;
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

pub(crate) fn read_scene_index(path: &Path, sim: &SimSection) -> Result<(Scene, Arc<SceneIndex>)> {
    let scene = read_scene(path)?;
    let index = sim
        .scene_index(scene.clone())
        .with_context(|| format!("{}: the scene has no finite extent", path.display()))?;
    Ok((scene, Arc::new(index)))
}

pub(crate) fn recording(path: &Path, scene: &SceneIndex) -> Result<Arc<Recording>> {
    Ok(Arc::new(scene.read_window(path)?))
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

pub(crate) fn check_layout(
    spec: &DriverSpec,
    scene: &Arc<SceneIndex>,
    rec: &Arc<Recording>,
    cfg: SimConfig,
) -> Result<()> {
    let probe = Env::new(scene.clone(), rec.clone(), cfg, 1);
    spec.check_layout(probe.layout())
}

/// How model selection ranks a run's snapshots on the validation split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Select {
    /// The lowest mean joint velocity-occupancy JSD (the default before 2026-12-24).
    Jsd,
    /// The default. Within 1.5 × the lowest snapshot JSD ([`TARGETS_JSD_SLACK`]), the lowest sum of the
    /// goal-failure, collision and off-road rates.
    #[default]
    Targets,
}

/// `--select targets` considers the snapshots whose validation joint JSD is at most this many
/// times the run's lowest. Relative to the run's own best rather than to the validation floor:
/// a validation split of one window has a floor from its two halves, which is not the test's
/// (0.033 against 0.063 on the demo's seed-2 data), while the rates of one run's snapshots
/// differ far more than their JSDs (BENCHMARKS.md, issue 23).
pub const TARGETS_JSD_SLACK: f64 = 1.5;

impl Select {
    /// The name written in eval.json.
    pub fn name(self) -> &'static str {
        match self {
            Self::Jsd => "jsd_joint",
            Self::Targets => "targets",
        }
    }

    /// The index of the chosen candidate (`None` when none has a JSD).
    pub fn choose(self, candidates: &[Candidate]) -> Option<usize> {
        // (index, JSD) of the candidates that have one
        let scored: Vec<(usize, f64)> = candidates
            .iter()
            .enumerate()
            .filter_map(|(i, c)| c.jsd_joint.filter(|v| v.is_finite()).map(|j| (i, j)))
            .collect();
        let (best, best_jsd) = scored.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1))?;
        match self {
            Self::Jsd => Some(best),
            Self::Targets => {
                let rates = |i: usize| {
                    let c = &candidates[i];
                    [c.goal_failure_rate, c.collision_rate, c.offroad_rate]
                        .iter()
                        .map(|r| r.unwrap_or(0.0))
                        .sum::<f64>()
                };
                let limit = TARGETS_JSD_SLACK * best_jsd;
                scored
                    .iter()
                    .filter(|&&(_, j)| j <= limit)
                    .min_by(|a, b| rates(a.0).total_cmp(&rates(b.0)).then(a.1.total_cmp(&b.1)))
                    .map(|&(i, _)| i)
            }
        }
    }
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
    /// Mean goal-failure rate over the validation windows.
    pub goal_failure_rate: Option<f64>,
    /// Mean collision rate (vehicles) over the validation windows.
    pub collision_rate: Option<f64>,
    /// Mean off-road rate (vehicles) over the validation windows.
    pub offroad_rate: Option<f64>,
}

/// Model selection of one run.
#[derive(Debug, Clone, Serialize)]
pub struct Selection {
    /// "validation".
    pub split: &'static str,
    /// "jsd_joint" or "targets" (`--select`).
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
pub fn evaluate(a: &EvalRequest) -> Result<EvalReport> {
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
                    goal_failure_rate: mean("goal_failure_rate"),
                    collision_rate: mean("collision_rate"),
                    offroad_rate: mean("offroad_rate"),
                });
                eprintln!(
                    "{}: snapshot epoch {epoch}: validation JSD vel-occ {:.4}, goal fail {:.3}, collided {:.3}, off-road {:.3}",
                    src.name(),
                    s.mean.unwrap_or(f64::NAN),
                    mean("goal_failure_rate").unwrap_or(f64::NAN),
                    mean("collision_rate").unwrap_or(f64::NAN),
                    mean("offroad_rate").unwrap_or(f64::NAN)
                );
            }
            if let Some(b) = a.select.choose(&candidates) {
                let b = &candidates[b];
                selected = Some((b.epoch, PathBuf::from(&b.path)));
            }
            selection = Some(Selection { split: "validation", metric: a.select.name(), candidates });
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

#[cfg(test)]
mod tests {
    use super::{Candidate, Select};

    fn c(epoch: usize, jsd: f64, goal: f64, coll: f64) -> Candidate {
        Candidate {
            epoch,
            path: format!("e{epoch}"),
            jsd_joint: Some(jsd),
            jsd_speed: None,
            jsd_occupancy: None,
            goal_failure_rate: Some(goal),
            collision_rate: Some(coll),
            offroad_rate: Some(0.0),
        }
    }

    #[test]
    fn targets_pick_the_lowest_rates_within_the_slack_and_jsd_the_lowest_jsd() {
        // the lowest JSD 0.07: within 1.5 × are 0.09, 0.07, 0.095 (not 0.12, the lowest rates)
        let cs =
            [c(100, 0.09, 0.40, 0.10), c(200, 0.12, 0.05, 0.00), c(300, 0.07, 0.30, 0.05), c(400, 0.095, 0.30, 0.05)];
        assert_eq!(Select::Jsd.choose(&cs), Some(2));
        assert_eq!(Select::Targets.choose(&cs), Some(2), "ties on rates go to the lower JSD");
        let cs2 = [c(100, 0.09, 0.10, 0.10), c(200, 0.12, 0.05, 0.00), c(300, 0.07, 0.30, 0.05)];
        assert_eq!(Select::Targets.choose(&cs2), Some(0));
        assert_eq!(Select::Jsd.choose(&cs2), Some(2));
        // candidates without a JSD are never chosen
        let mut none = c(500, 0.0, 0.0, 0.0);
        none.jsd_joint = None;
        assert_eq!(Select::Targets.choose(std::slice::from_ref(&none)), None);
        assert_eq!(Select::Targets.choose(&[none.clone(), c(600, 0.2, 1.0, 1.0)]), Some(1));
        assert_eq!(Select::Jsd.choose(&[none, c(600, 0.2, 1.0, 1.0)]), Some(1));
    }
}
