//! `vibe-train eval` and `vibe-train rollout`: the command-line faces of [`crate::eval::run`] and
//! [`crate::eval::protocol`]. A `--run` / `--policy` is a training output folder, a `.ot` inside one,
//! or a `builtin:…` baseline ([`crate::eval::run::RunSource`]); what `eval` writes is described in
//! [`crate::eval::run`].

use crate::eval::metrics::{compare, samples};
use crate::eval::protocol::{score_rows, simulate, write_rollout, AfterGoal, DEFAULT_WINDOW};
use crate::eval::run::{check_layout, evaluate, markdown, read_scene_index, recording, EvalRequest, RunSource, Select};
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Evaluate trained policies on held-out windows against the data.
#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// The scene map (GeoJSON).
    #[arg(long)]
    pub scene: PathBuf,
    /// Held-out test trajectories (e.g. `test.csv` from `vibe-train prepare`).
    #[arg(long)]
    pub test: PathBuf,
    /// Validation trajectories: pick each run's best snapshot there (by `--select`).
    #[arg(long)]
    pub val: Option<PathBuf>,
    /// How a run's snapshot is chosen on the validation split: `jsd` (the lowest joint
    /// velocity-occupancy JSD) or `targets` (of the snapshots whose joint JSD is at most 1.5 × the
    /// lowest snapshot's, the lowest sum of goal-failure, collision and off-road rates, ties to
    /// the lower JSD).
    #[arg(long, value_enum, default_value_t = Select::Targets)]
    pub select: Select,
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
    /// builtin:linear. With --from, the run whose simulator settings (goal radius, off-road
    /// tolerance) score the file, and its label.
    #[arg(long)]
    pub policy: String,
    /// Score these simulated trajectories of the window instead of simulating (trajectory CSV with
    /// a `controlled` column: `vibe-policy rollout`'s, or a simulator's such as the SUMO example's).
    #[arg(long, value_name = "CSV")]
    pub from: Option<PathBuf>,
    /// Draw actions from the policy's Gaussian with this seed (default: the mean action).
    #[arg(long)]
    pub seed: Option<u64>,
    /// A driven vehicle that reaches its goal before its recording ends leaves the scene there,
    /// or stays until its recorded last frame (as `vibe-train eval --after-goal`).
    #[arg(long, value_enum, default_value_t = AfterGoal::Leave)]
    pub after_goal: AfterGoal,
    /// Where to write the simulated trajectories (CSV, same columns plus controlled,
    /// window_start, policy); not with --from.
    #[arg(long, required_unless_present = "from", conflicts_with = "from")]
    pub out: Option<PathBuf>,
}

impl From<&EvalArgs> for EvalRequest {
    fn from(a: &EvalArgs) -> Self {
        Self {
            scene: a.scene.clone(),
            test: a.test.clone(),
            val: a.val.clone(),
            runs: a.runs.clone(),
            seeds: a.seeds.clone(),
            window: a.window,
            max_snapshots: a.max_snapshots,
            after_goal: a.after_goal,
            select: a.select,
            out: a.out.clone(),
        }
    }
}

/// Run `vibe-train eval`.
pub fn run_eval(a: &EvalArgs) -> Result<()> {
    let report = evaluate(&EvalRequest::from(a))?;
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
    let rolled = match &a.from {
        Some(from) => {
            let table = vibe_shared::formats::trajectory::read_trajectories(from)?;
            let column = table.extra_columns.iter().position(|c| c == "controlled").with_context(|| {
                format!("{}: no `controlled` column (1 for a driven vehicle's rows, 0 for the others)", from.display())
            })?;
            let mut controlled = Vec::with_capacity(table.rows.len());
            for (i, r) in table.rows.iter().enumerate() {
                controlled.push(match r.extra.get(column).map(String::as_str) {
                    Some("1") => true,
                    Some("0") => false,
                    other => anyhow::bail!(
                        "{}:{}: field `controlled` (track {}, frame {}): expected 0 or 1, got {:?}",
                        from.display(),
                        i + 2,
                        r.point.track_id,
                        r.point.frame_id,
                        other.unwrap_or("")
                    ),
                });
            }
            let points: Vec<_> = table.points().copied().collect();
            score_rows(&scene, &rec, cfg, &points, &controlled)
                .map_err(|e| anyhow::anyhow!("{}: {e:#}", from.display()))?
        }
        None => {
            tch::set_num_threads(1);
            let mut driver = spec.build(a.seed)?;
            let rolled = simulate(&scene, &rec, cfg, a.after_goal, rec.first_frame, rec.frames(), driver.as_mut())
                .map_err(|e| anyhow::anyhow!("{}: {e}", a.window.display()))?;
            let out = a.out.as_deref().context("--out")?;
            if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            }
            write_rollout(out, &rolled, rec.first_frame, &label)?;
            rolled
        }
    };
    let data = samples(&crate::eval::protocol::data_points(&rec, rec.first_frame, rec.frames()), &scene, rec.dt);
    let sim = samples(&rolled.points, &scene, rec.dt);
    let m = compare(&data, &sim, &crate::eval::metrics::Grids::of(&scene));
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
    match (&a.from, &a.out) {
        (Some(from), _) => vibe_shared::outln!("scored {}", from.display())?,
        (None, Some(out)) => vibe_shared::outln!("wrote {}", out.display())?,
        (None, None) => {}
    }
    Ok(())
}
