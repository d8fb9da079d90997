//! The evaluation protocol: held-out windows, every vehicle driven by a [`Driver`], the others
//! played back, no termination on collision, metrics per window, and the real-data floor.
//! The rules (windows, simulation of a window, goal failure, baselines, floor) are
//! `docs/evaluation-protocol.md`, included below.
#![doc = include_str!("../../../docs/evaluation-protocol.md")]

use super::metrics::{compare, samples, Grids, Samples};
use crate::learn::net::{NetConfig, Policy, Shape};
use crate::learn::ppo::mean_actions;
use crate::sim::obs::ObsLayout;
use crate::sim::record::Recording;
use crate::sim::routes::Routes;
use crate::sim::world::{Control, Env, SceneIndex, SimConfig, StepInfo};
use anyhow::{Context, Result};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use vibe_shared::formats::scene::Bounds;
use vibe_shared::formats::trajectory::{write_trajectories, TrajectoryRow, TrajectoryTable};
use vibe_shared::rng::SplitMix64;
use vibe_shared::{GroundPoint, TrajectoryPoint};

/// The paper's window length, steps (frames).
pub const DEFAULT_WINDOW: usize = 4000;

/// One held-out window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Window {
    /// Its index.
    pub index: usize,
    /// Its first frame (file numbering).
    pub start_frame: u32,
    /// Frames in it.
    pub steps: usize,
}

/// The windows of a recording (see the module documentation).
pub fn windows(rec: &Recording, steps: usize) -> Vec<Window> {
    let frames = rec.frames();
    let steps = steps.max(2);
    if frames < steps {
        return vec![Window { index: 0, start_frame: rec.first_frame, steps: frames }];
    }
    (0..frames / steps).map(|i| Window { index: i, start_frame: rec.first_frame + (i * steps) as u32, steps }).collect()
}

/// The recorded points of frames `start .. start + steps`.
pub fn data_points(rec: &Recording, start: u32, steps: usize) -> Vec<TrajectoryPoint> {
    let mut out = Vec::new();
    for f in start..start + steps as u32 {
        for &t in rec.active(f) {
            let s = rec.tracks[t as usize].at(f).expect("active");
            out.push(rec.point(t as usize, f, s));
        }
    }
    out
}

/// Chooses the actions of the vehicles under control.
pub trait Driver {
    /// A name for files and tables.
    fn label(&self) -> String;
    /// Whether this driver replays the recording (the simulator then moves every driven vehicle
    /// to its recorded next state, heading included, and `act` is not called).
    fn replays(&self) -> bool {
        false
    }
    /// The routes of this driver's observations (a policy's, learnt from its training split);
    /// the simulator uses them for the route waypoints.
    fn routes(&self) -> Option<Arc<Routes>> {
        None
    }
    /// Actions (`(forward, left)` metres per step) for the occupied `slots` of `env`, one per
    /// slot into `out` (same order).
    fn act(&mut self, env: &Env, slots: &[usize], out: &mut [[f64; 2]]) -> Result<()>;
}

/// Replays the recording: each vehicle moves to its recorded next position.
#[derive(Debug, Clone, Copy, Default)]
pub struct ExpertDriver;

impl Driver for ExpertDriver {
    fn label(&self) -> String {
        "expert".into()
    }
    fn replays(&self) -> bool {
        true
    }
    fn act(&mut self, env: &Env, slots: &[usize], out: &mut [[f64; 2]]) -> Result<()> {
        for (o, &k) in out.iter_mut().zip(slots) {
            *o = env.expert_action(k).unwrap_or([0.0, 0.0]);
        }
        Ok(())
    }
}

/// Does nothing: every vehicle stays where it entered (a policy that must fail the metrics).
#[derive(Debug, Clone, Copy, Default)]
pub struct ZeroDriver;

impl Driver for ZeroDriver {
    fn label(&self) -> String {
        "zero".into()
    }
    fn act(&mut self, _env: &Env, _slots: &[usize], out: &mut [[f64; 2]]) -> Result<()> {
        out.iter_mut().for_each(|o| *o = [0.0, 0.0]);
        Ok(())
    }
}

/// The `(forward, left)` action of a world displacement `(dx, dy)` for an agent heading `psi`.
fn action_of(psi: f64, dx: f64, dy: f64) -> [f64; 2] {
    let (sn, cs) = psi.sin_cos();
    [cs * dx + sn * dy, -sn * dx + cs * dy]
}

/// Constant velocity: every vehicle keeps the velocity (speed and direction) it had when it
/// entered control.
#[derive(Debug, Clone, Default)]
pub struct ConstantVelocityDriver {
    /// Per track index: the velocity it entered with, m/s.
    entered: BTreeMap<usize, (f64, f64)>,
}

impl Driver for ConstantVelocityDriver {
    fn label(&self) -> String {
        "cv".into()
    }
    fn act(&mut self, env: &Env, slots: &[usize], out: &mut [[f64; 2]]) -> Result<()> {
        let dt = env.recording().dt;
        for (o, &k) in out.iter_mut().zip(slots) {
            let (Some(t), Some(s)) = (env.slot_track(k), env.slot_state(k)) else { continue };
            let (vx, vy) = *self.entered.entry(t).or_insert((s.vx, s.vy));
            *o = action_of(s.psi, vx * dt, vy * dt);
        }
        Ok(())
    }
}

/// Straight to the recorded end: every vehicle drives in a straight line at its recorded mean
/// speed (path length over duration) towards its recorded last position, and stops there.
#[derive(Debug, Clone, Copy, Default)]
pub struct LinearDriver;

impl Driver for LinearDriver {
    fn label(&self) -> String {
        "linear".into()
    }
    fn act(&mut self, env: &Env, slots: &[usize], out: &mut [[f64; 2]]) -> Result<()> {
        let rec = env.recording();
        for (o, &k) in out.iter_mut().zip(slots) {
            let (Some(t), Some(s)) = (env.slot_track(k), env.slot_state(k)) else { continue };
            let states = &rec.tracks[t].states;
            let path: f64 = states.windows(2).map(|w| w[0].position().distance(w[1].position())).sum();
            let duration = (states.len().max(2) - 1) as f64 * rec.dt;
            let step = path / duration * rec.dt;
            let end = states.last().map_or(s.position(), |e| e.position());
            let (dx, dy) = (end.x - s.x, end.y - s.y);
            let left = dx.hypot(dy);
            *o = if left <= step || left < 1e-9 {
                action_of(s.psi, dx, dy)
            } else {
                action_of(s.psi, dx * step / left, dy * step / left)
            };
        }
        Ok(())
    }
}

/// A learnt policy: the mean action, or with a seed a draw from its Gaussian.
#[derive(Debug)]
pub struct PolicyDriver {
    policy: Policy,
    routes: Arc<Routes>,
    label: String,
    obs: Vec<f32>,
    sample: Option<SplitMix64>,
}

impl Driver for PolicyDriver {
    fn label(&self) -> String {
        self.label.clone()
    }
    fn routes(&self) -> Option<Arc<Routes>> {
        Some(self.routes.clone())
    }
    fn act(&mut self, env: &Env, slots: &[usize], out: &mut [[f64; 2]]) -> Result<()> {
        if slots.is_empty() {
            return Ok(());
        }
        let len = env.layout().len();
        self.obs.resize(len * slots.len(), 0.0);
        for (i, &k) in slots.iter().enumerate() {
            env.observe(k, &mut self.obs[i * len..(i + 1) * len]);
        }
        let acts = tch::no_grad(|| mean_actions(&self.policy, &self.obs, len));
        anyhow::ensure!(
            acts.len() == slots.len(),
            "{}: the policy gave {} actions for {}",
            self.label,
            acts.len(),
            slots.len()
        );
        let std = match &self.sample {
            Some(_) => {
                let v = crate::learn::net::values(&self.policy.log_std.exp());
                [v.first().copied().unwrap_or(0.0) as f64, v.get(1).copied().unwrap_or(0.0) as f64]
            }
            None => [0.0, 0.0],
        };
        let shield = crate::sim::shield::Shield::of(env.layout());
        for ((o, a), row) in out.iter_mut().zip(acts).zip(self.obs.chunks_exact(len)) {
            *o = match &mut self.sample {
                Some(rng) => [a[0] + std[0] * rng.normal(), a[1] + std[1] * rng.normal()],
                None => a,
            };
            if let Some(s) = &shield {
                *o = s.apply(row, *o);
            }
        }
        Ok(())
    }
}

/// What drives the vehicles, in a form every worker thread can build its own driver from
/// (libtorch tensors are not shared between threads).
#[derive(Debug, Clone, PartialEq)]
pub enum DriverSpec {
    /// [`ExpertDriver`].
    Expert,
    /// [`ZeroDriver`].
    Zero,
    /// [`ConstantVelocityDriver`].
    ConstantVelocity,
    /// [`LinearDriver`].
    Linear,
    /// A policy's weights with the network configuration and observation layout of its run.
    Policy {
        /// The `.ot` weights.
        weights: PathBuf,
        /// Network sizes (the run's `config.toml`).
        net: NetConfig,
        /// The observation layout (the run's `layout.json`).
        layout: ObsLayout,
        /// The routes of its observations (the run's `routes.json`).
        routes: Arc<Routes>,
        /// Name in files and tables.
        label: String,
    },
}

impl DriverSpec {
    /// Build a driver; with `seed`, a policy samples its actions from that seed.
    pub fn build(&self, seed: Option<u64>) -> Result<Box<dyn Driver>> {
        Ok(match self {
            Self::Expert => Box::new(ExpertDriver),
            Self::Zero => Box::new(ZeroDriver),
            Self::ConstantVelocity => Box::new(ConstantVelocityDriver::default()),
            Self::Linear => Box::new(LinearDriver),
            Self::Policy { weights, net, layout, routes, label } => {
                let mut policy = Policy::new(Shape::of(layout), net, tch::Device::Cpu);
                policy.vs.load(weights).map_err(|e| {
                    // libtorch's messages run over several lines: the first says what is wrong
                    let e = e.to_string();
                    let first = e.lines().next().unwrap_or("");
                    anyhow::anyhow!("{}: cannot load the policy: {first}", weights.display())
                })?;
                Box::new(PolicyDriver {
                    policy,
                    routes: routes.clone(),
                    label: label.clone(),
                    obs: Vec::new(),
                    sample: seed.map(|s| SplitMix64::new(s ^ 0xE7A1_5EED)),
                })
            }
        })
    }

    /// The name in files and tables.
    pub fn label(&self) -> String {
        match self {
            Self::Expert => "expert".into(),
            Self::Zero => "zero".into(),
            Self::ConstantVelocity => "cv".into(),
            Self::Linear => "linear".into(),
            Self::Policy { label, .. } => label.clone(),
        }
    }

    /// Check that a policy's observation layout is the one this scene and data give.
    pub fn check_layout(&self, env_layout: &ObsLayout) -> Result<()> {
        if let Self::Policy { layout, weights, .. } = self {
            anyhow::ensure!(
                layout.lidar == env_layout.lidar
                    && layout.stack == env_layout.stack
                    && layout.route_ahead_m == env_layout.route_ahead_m
                    && layout.motion == env_layout.motion
                    && layout.pace == env_layout.pace
                    && layout.exit_ids == env_layout.exit_ids,
                "{}: the policy was trained on another observation layout (beams {}, stack {}, exits {:?}) than this \
                 scene gives (beams {}, stack {}, exits {:?})",
                weights.display(),
                layout.lidar.beams,
                layout.stack,
                layout.exit_ids,
                env_layout.lidar.beams,
                env_layout.stack,
                env_layout.exit_ids
            );
        }
        Ok(())
    }
}

/// One simulated window.
#[derive(Debug, Clone, PartialEq)]
pub struct Rolled {
    /// Every agent present at every frame (driven ones at their simulated state).
    pub points: Vec<TrajectoryPoint>,
    /// Whether each point's agent was driven.
    pub controlled: Vec<bool>,
    /// Vehicles driven.
    pub driven: usize,
    /// Driven vehicles whose recording ended inside the window.
    pub finished: usize,
    /// Of those, the ones that did not reach their goal or left the scene's bounds.
    pub failed: usize,
    /// Vehicles that found no free slot (played back instead; should be 0).
    pub overflow: u64,
}

impl Rolled {
    /// The goal-failure rate (`None` when no driven vehicle finished).
    pub fn goal_failure_rate(&self) -> Option<f64> {
        (self.finished > 0).then(|| self.failed as f64 / self.finished as f64)
    }
}

#[derive(Debug, Clone, Copy)]
struct Episode {
    track: usize,
    reached: bool,
    left_map: bool,
}

/// What happens to a driven vehicle that reaches its goal before its recording ends (see the
/// module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum AfterGoal {
    /// It leaves the scene there (the default, as in training).
    #[default]
    Leave,
    /// It goes on being driven until its recorded last frame (the earlier protocol).
    Stay,
}

/// Simulate frames `start .. start + steps` of `rec` with every vehicle driven by `driver`.
/// `cfg` is the run's simulator settings (its `goal_radius_m` defines reaching the goal).
pub fn simulate(
    scene: &Arc<SceneIndex>,
    rec: &Arc<Recording>,
    cfg: SimConfig,
    after_goal: AfterGoal,
    start: u32,
    steps: usize,
    driver: &mut dyn Driver,
) -> Result<Rolled> {
    let end = start + steps.max(1) as u32 - 1;
    let most = (start..=end)
        .map(|f| rec.active(f).iter().filter(|&&t| rec.tracks[t as usize].class.is_vehicle()).count())
        .max()
        .unwrap_or(0);
    // no termination on collision; released at the goal unless told otherwise (the replay never)
    let release_at_goal = after_goal == AfterGoal::Leave && !driver.replays();
    let sim_cfg = SimConfig { end_on_collision: false, release_at_goal, ..cfg };
    // a slot freed in a step is reusable only in the next, so arrivals may need more than `most`
    let slots = 2 * most + 1;
    let mut env = Env::new(scene.clone(), rec.clone(), sim_cfg, slots);
    if let Some(routes) = driver.routes() {
        env.set_routes(routes);
    }
    env.reset(start, &Control::Vehicles)?;
    let bounds = map_bounds(scene, rec);
    let mut eps: Vec<Option<Episode>> = vec![None; slots];
    // episodes that ended (at the goal or after the recording), scored together at the end
    let mut closed: Vec<Episode> = Vec::new();
    let mut out = Rolled { points: Vec::new(), controlled: Vec::new(), driven: 0, finished: 0, failed: 0, overflow: 0 };
    let check = |env: &Env, k: usize, ep: &mut Episode| {
        if let Some(s) = env.slot_state(k) {
            ep.reached |= env.slot_at_goal(k);
            if let Some(b) = &bounds {
                ep.left_map |= !b.contains(s.position());
            }
        }
    };
    let record = |env: &Env, out: &mut Rolled| {
        for (t, s, slot) in env.agents() {
            out.points.push(rec.point(t, env.frame(), &s));
            out.controlled.push(slot.is_some());
        }
    };
    for (k, e) in eps.iter_mut().enumerate() {
        if let Some(track) = env.slot_track(k) {
            let mut ep = Episode { track, reached: false, left_map: false };
            check(&env, k, &mut ep);
            *e = Some(ep);
            out.driven += 1;
        }
    }
    record(&env, &mut out);
    let mut actions = vec![[0.0; 2]; slots];
    let mut info = vec![StepInfo::default(); slots];
    let mut occupied = Vec::with_capacity(slots);
    let mut acts = Vec::with_capacity(slots);
    while env.frame() < end {
        occupied.clear();
        occupied.extend((0..slots).filter(|&k| env.slot_track(k).is_some()));
        acts.clear();
        acts.resize(occupied.len(), [0.0; 2]);
        if driver.replays() {
            env.step_replay(&mut info);
        } else {
            driver.act(&env, &occupied, &mut acts)?;
            actions.iter_mut().for_each(|a| *a = [0.0; 2]);
            for (&k, a) in occupied.iter().zip(&acts) {
                actions[k] = *a;
            }
            env.step(&actions, &mut info)?;
        }
        for k in 0..slots {
            let i = info[k];
            if i.timeout || (i.done && i.goal) {
                // after its recording, or left at its goal (release_at_goal)
                if let Some(mut ep) = eps[k].take() {
                    ep.reached |= i.goal;
                    closed.push(ep);
                }
            } else if let (true, Some(track)) = (i.entered, env.slot_track(k)) {
                let mut ep = Episode { track, reached: false, left_map: false };
                check(&env, k, &mut ep);
                eps[k] = Some(ep);
                out.driven += 1;
            } else if i.occupied {
                if let Some(ep) = eps[k].as_mut() {
                    check(&env, k, ep);
                }
            }
        }
        record(&env, &mut out);
    }
    // a vehicle finished inside the window when its recording ends in it (on its last frame
    // included), whenever and however its episode ended
    closed.extend(eps.into_iter().flatten());
    for ep in closed.iter().filter(|ep| rec.tracks[ep.track].last_frame() <= end) {
        out.finished += 1;
        out.failed += (!ep.reached || ep.left_map) as usize;
    }
    out.overflow = env.overflow;
    Ok(out)
}

/// Score simulated trajectories made elsewhere (the policy runtime, a simulator) of the window
/// `rec` as [`simulate`] scores its own: `points` are every road user's rows, `controlled[i]`
/// says whether row `i` is a driven vehicle's. A driven vehicle reached its goal when one of its
/// rows is within reach of the goal its recorded end gives (`cfg`); it failed when it did not or
/// left the map's bounds. The error names a driven track the window does not have.
pub fn score_rows(
    scene: &Arc<SceneIndex>,
    rec: &Recording,
    cfg: SimConfig,
    points: &[TrajectoryPoint],
    controlled: &[bool],
) -> Result<Rolled> {
    let bounds = map_bounds(scene, rec);
    let mut eps: BTreeMap<u32, Episode> = BTreeMap::new();
    for (p, _) in points.iter().zip(controlled).filter(|(_, &c)| c) {
        let track = match eps.get(&p.track_id) {
            Some(ep) => ep.track,
            None => rec
                .track_index(p.track_id)
                .with_context(|| format!("driven track {} (frame {}) is not in the window", p.track_id, p.frame_id))?,
        };
        let t = &rec.tracks[track];
        let last = t.states.last().expect("tracks have states").position();
        let (goal, reach) = scene.goal_and_reach(last, &cfg);
        let here = GroundPoint::new(p.x, p.y);
        let ep = eps.entry(p.track_id).or_insert(Episode { track, reached: false, left_map: false });
        ep.reached |= scene.within_reach(goal, here, reach);
        if let Some(b) = &bounds {
            ep.left_map |= !b.contains(here);
        }
    }
    let end = rec.last_frame();
    let mut out = Rolled {
        points: points.to_vec(),
        controlled: controlled.to_vec(),
        driven: eps.len(),
        finished: 0,
        failed: 0,
        overflow: 0,
    };
    for ep in eps.values().filter(|ep| rec.tracks[ep.track].last_frame() <= end) {
        out.finished += 1;
        out.failed += (!ep.reached || ep.left_map) as usize;
    }
    Ok(out)
}

/// The map a driven vehicle must stay on: the bounding box of the scene and of every recorded
/// position (recordings run past the mapped roads; leaving where the data went is leaving).
fn map_bounds(scene: &SceneIndex, rec: &Recording) -> Option<Bounds> {
    let mut b = scene.scene.bounds()?;
    for s in rec.tracks.iter().flat_map(|t| &t.states) {
        b.min.x = b.min.x.min(s.x);
        b.min.y = b.min.y.min(s.y);
        b.max.x = b.max.x.max(s.x);
        b.max.y = b.max.y.max(s.y);
    }
    Some(b)
}

/// Write a simulated window as trajectory CSV in the data's columns plus `controlled` (1 when
/// the agent was driven), `window_start` (the window's first frame) and `policy` (the driver).
pub fn write_rollout(path: &Path, rolled: &Rolled, window_start: u32, policy: &str) -> Result<()> {
    let policy = policy.replace([',', '"', '\n'], "_");
    let rows = rolled
        .points
        .iter()
        .zip(&rolled.controlled)
        .map(|(p, &c)| TrajectoryRow {
            point: *p,
            extra: vec![(c as u8).to_string(), window_start.to_string(), policy.clone()],
        })
        .collect();
    let table =
        TrajectoryTable { extra_columns: vec!["controlled".into(), "window_start".into(), "policy".into()], rows };
    write_trajectories(path, &table).map_err(|e| anyhow::anyhow!("{e}"))
}

/// The metrics of one simulated window (and seed).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct WindowResult {
    /// Window index.
    pub window: usize,
    /// Its first frame.
    pub start_frame: u32,
    /// The evaluation seed (`None`: mean actions).
    pub eval_seed: Option<u64>,
    /// Vehicles driven.
    pub controlled_cars: usize,
    /// Where its rollout CSV was written, relative to the output folder.
    pub rollout_csv: Option<String>,
    /// Metric values by key.
    pub metrics: BTreeMap<String, Option<f64>>,
}

/// Data, scene and grids shared by every evaluation of one split.
#[derive(Debug)]
pub struct Split {
    /// The scene.
    pub scene: Arc<SceneIndex>,
    /// The recording.
    pub rec: Arc<Recording>,
    /// The grids.
    pub grids: Grids,
    /// Its windows.
    pub windows: Vec<Window>,
    /// The data's samples of each window.
    pub data: Vec<Samples>,
}

impl Split {
    /// Cut a recording into windows of `window` frames and take the data's samples.
    pub fn new(scene: Arc<SceneIndex>, rec: Arc<Recording>, window: usize) -> Self {
        let grids = Grids::of(&scene);
        let windows = windows(&rec, window);
        let data =
            windows.par_iter().map(|w| samples(&data_points(&rec, w.start_frame, w.steps), &scene, rec.dt)).collect();
        Self { scene, rec, grids, windows, data }
    }

    /// Simulate every window with every seed (in parallel) in `sim_scene` (the scene indexed with
    /// the run's LiDAR settings) and score it against the data; with `rollouts = Some((out_dir, prefix))` each rollout is written to
    /// `out_dir/prefix_wNNN[_sS].csv`.
    pub fn evaluate(
        &self,
        sim_scene: &Arc<SceneIndex>,
        spec: &DriverSpec,
        cfg: SimConfig,
        after_goal: AfterGoal,
        seeds: &[Option<u64>],
        rollouts: Option<(&Path, &str)>,
    ) -> Result<Vec<WindowResult>> {
        let jobs: Vec<(usize, Option<u64>)> =
            (0..self.windows.len()).flat_map(|w| seeds.iter().map(move |&s| (w, s))).collect();
        jobs.par_iter()
            .map(|&(wi, seed)| {
                let w = self.windows[wi];
                let mut driver = spec.build(seed.map(|s| s ^ (wi as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)))?;
                let rolled = simulate(sim_scene, &self.rec, cfg, after_goal, w.start_frame, w.steps, driver.as_mut())
                    .with_context(|| format!("window {wi} (frame {})", w.start_frame))?;
                let sim = samples(&rolled.points, &self.scene, self.rec.dt);
                let mut metrics = compare(&self.data[wi], &sim, &self.grids);
                metrics.insert("goal_failure_rate".into(), rolled.goal_failure_rate());
                let rollout_csv = match rollouts {
                    Some((dir, prefix)) => {
                        let name = match seed {
                            Some(s) => format!("{prefix}_w{wi:03}_s{s}.csv"),
                            None => format!("{prefix}_w{wi:03}.csv"),
                        };
                        write_rollout(&dir.join(&name), &rolled, w.start_frame, &driver.label())?;
                        Some(name)
                    }
                    None => None,
                };
                Ok(WindowResult {
                    window: wi,
                    start_frame: w.start_frame,
                    eval_seed: seed,
                    controlled_cars: rolled.driven,
                    rollout_csv,
                    metrics,
                })
            })
            .collect()
    }

    /// The real-data floor: (method, pairs, per-pair metrics); see the module documentation.
    pub fn floor(&self) -> (&'static str, Vec<BTreeMap<String, Option<f64>>>) {
        let dt = self.rec.dt;
        let mut pairs: Vec<BTreeMap<String, Option<f64>>> = if self.windows.len() >= 2 {
            (0..self.windows.len() / 2)
                .map(|i| compare(&self.data[2 * i], &self.data[2 * i + 1], &self.grids))
                .collect()
        } else {
            let w = self.windows[0];
            let half = w.steps / 2;
            let a = samples(&data_points(&self.rec, w.start_frame, half), &self.scene, dt);
            let b = samples(&data_points(&self.rec, w.start_frame + half as u32, w.steps - half), &self.scene, dt);
            vec![compare(&a, &b, &self.grids)]
        };
        // the rates: the data's own, averaged over every window
        let mean = |f: &dyn Fn(&Samples) -> Option<f64>| {
            let v: Vec<f64> = self.data.iter().filter_map(f).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        let coll = mean(&|s| (s.vehicles > 0).then(|| s.vehicles_collided as f64 / s.vehicles as f64));
        let off = mean(&|s| (s.vehicles > 0).then(|| s.vehicles_offroad as f64 / s.vehicles as f64));
        for p in &mut pairs {
            p.insert("collision_rate".into(), coll);
            p.insert("offroad_rate".into(), off);
            p.insert("goal_failure_rate".into(), None);
        }
        (if self.windows.len() >= 2 { "alternate-windows" } else { "window-halves" }, pairs)
    }
}

/// Mean, sample standard deviation and count of a metric's defined values.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Stat {
    /// Mean (`None` when no value).
    pub mean: Option<f64>,
    /// Sample standard deviation (n − 1; 0 for one value).
    pub std: Option<f64>,
    /// Values averaged.
    pub n: usize,
}

impl Stat {
    /// The statistics of the defined values.
    pub fn of(values: impl IntoIterator<Item = Option<f64>>) -> Self {
        let v: Vec<f64> = values.into_iter().flatten().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return Self { mean: None, std: None, n };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        let std = if n > 1 { (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt() } else { 0.0 };
        Self { mean: Some(mean), std: Some(std), n }
    }
}

/// Per-metric statistics over many metric maps.
pub fn stats<'a>(maps: impl IntoIterator<Item = &'a BTreeMap<String, Option<f64>>> + Clone) -> BTreeMap<String, Stat> {
    super::metrics::metric_infos()
        .iter()
        .map(|m| (m.key.to_string(), Stat::of(maps.clone().into_iter().map(|x| x.get(m.key).copied().flatten()))))
        .collect()
}
