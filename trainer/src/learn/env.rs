//! The simulator as a [`VecEnv`] for the learners, and the expert's (observation, action) pairs.
//!
//! How episodes start and end is each algorithm's choice ([`Episodes`]):
//! - GAIL: the agent starts where an expert trajectory starts and runs to its end;
//! - Horizon GAIL: it starts at a random expert state with the whole scene restored to that
//!   moment and acts for `H` steps (then the episode is cut and its return bootstraps);
//! - PS-GAIL: several vehicles of one moment share the policy, for at most a number of steps.
//!
//! Every episode ends early at the goal and at a collision (with an agent or the scene). A
//! collision (or leaving the road) is terminal: the agent loses the rewards it would have earned.
//! Reaching the goal is *not* terminal for the learner: the return bootstraps from the critic at
//! the observation before the goal step (the slot is released, so there is none after it).
//! With GAIL's positive reward −log D a terminal goal would make every step short of the goal
//! worth more than arriving (a survival bias that teaches the policy to dawdle; Kostrikov et al.
//! 2019 on absorbing states); bootstrapping makes arriving neither better nor worse than driving
//! on like the expert. The end of the agent's recording is treated as terminal: the expert's data
//! stops there too.

use super::ppo::{Outcome, VecEnv};
use crate::sim::record::Recording;
use crate::sim::routes::Routes;
use crate::sim::world::{Control, Env, SceneIndex, SimConfig, StepInfo};
use crate::sim::Batch;
use rayon::prelude::*;
use std::sync::Arc;
use vibe_shared::rng::SplitMix64;

/// How an environment's episodes start and end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Episodes {
    /// From a vehicle track's first frame to its end (GAIL).
    Full,
    /// From a random state of a vehicle track, for at most `horizon` steps (Horizon GAIL).
    Horizon(usize),
    /// `agents` vehicles present at a random frame, for at most `max_steps` steps (PS-GAIL).
    Shared {
        /// Controlled vehicles (at most the slot count).
        agents: usize,
        /// Steps before the episode is cut.
        max_steps: usize,
    },
}

/// Reward augmentation (Bhattacharyya et al. 2019, RAIL): what a step that ends an episode by a
/// collision with another agent, or by leaving the road, costs on top of the discriminator's
/// reward. Both 0 by default (plain GAIL: the terminal step only loses the rewards to come).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Penalties {
    /// Cost of a collision with another agent (either's fault).
    pub collision: f32,
    /// Cost of leaving the road.
    pub offroad: f32,
}

/// Vehicle tracks long enough to learn from (at least two frames), as (track index, frames).
pub fn vehicle_tracks(rec: &Recording) -> Vec<(usize, usize)> {
    rec.tracks
        .iter()
        .enumerate()
        .filter(|(_, t)| t.class.is_vehicle() && t.states.len() >= 2)
        .map(|(i, t)| (i, t.states.len()))
        .collect()
}

/// The simulator's environments as learner rows (`envs × slots`).
pub struct SimVecEnv {
    batch: Batch,
    episodes: Episodes,
    tracks: Vec<(usize, usize)>,
    /// Cumulative state counts of `tracks` (for uniform sampling over expert states).
    cumulative: Vec<usize>,
    steps: Vec<usize>,
    rng: SplitMix64,
    info: Vec<StepInfo>,
    after: Vec<f32>,
    /// The observations before the step (the bootstrap of an episode that reached its goal).
    before: Vec<f32>,
    /// Whether the goal ends the return (an ablation; false by default).
    goal_terminal: bool,
    /// Environment rewards at a step that ends the episode by a collision with an agent and by
    /// leaving the road (reward augmentation; 0 by default).
    penalties: Penalties,
    /// Episodes started.
    pub episodes_started: u64,
    /// Per-step outcome counts since the last [`take_counts`](Self::take_counts): goals,
    /// collisions with agents, off-road, recording ends.
    counts: [u64; 4],
}

impl SimVecEnv {
    /// `envs` environments of `slots` slots over a scene and recording (`slots` is 1 except for
    /// shared episodes). Fails when the recording has no vehicle track to learn from.
    pub fn new(
        scene: Arc<SceneIndex>,
        rec: Arc<Recording>,
        cfg: SimConfig,
        envs: usize,
        slots: usize,
        episodes: Episodes,
        seed: u64,
    ) -> anyhow::Result<Self> {
        let tracks = vehicle_tracks(&rec);
        anyhow::ensure!(!tracks.is_empty(), "the recording has no vehicle track with two or more frames");
        let cumulative = tracks
            .iter()
            .scan(0, |acc, &(_, n)| {
                *acc += n - 1;
                Some(*acc)
            })
            .collect();
        let batch =
            Batch::new((0..envs.max(1)).map(|_| Env::new(scene.clone(), rec.clone(), cfg, slots.max(1))).collect());
        let rows = batch.rows();
        let len = batch.layout().len();
        let mut me = Self {
            batch,
            episodes,
            tracks,
            cumulative,
            steps: vec![0; envs.max(1)],
            rng: SplitMix64::new(seed),
            info: vec![StepInfo::default(); rows],
            after: vec![0.0; rows * len],
            before: vec![0.0; rows * len],
            goal_terminal: false,
            penalties: Penalties::default(),
            episodes_started: 0,
            counts: [0; 4],
        };
        for e in 0..me.steps.len() {
            me.restart(e)?;
        }
        Ok(me)
    }

    /// Make reaching the goal end the return (true: the behaviour before session 5, for the
    /// ablation) or bootstrap from the observation before it (false, the default).
    pub fn set_goal_terminal(&mut self, terminal: bool) {
        self.goal_terminal = terminal;
    }

    /// Add these penalties to the rewards of steps that end an episode by a collision or off the
    /// road (RAIL's reward augmentation; the discriminator's reward is added in the epoch).
    pub fn set_penalties(&mut self, penalties: Penalties) {
        self.penalties = penalties;
    }

    /// Use `routes` for the route waypoints of every environment (agents under control now
    /// pick theirs again; see [`Env::set_routes`]).
    pub fn set_routes(&mut self, routes: &Arc<Routes>) {
        for env in self.batch.envs_mut() {
            env.set_routes(routes.clone());
        }
    }

    /// The batch (for its layout and environments).
    pub fn batch(&self) -> &Batch {
        &self.batch
    }

    /// Change the episode rule (the curricula of PS-GAIL and Horizon GAIL); running episodes
    /// finish under the old one.
    pub fn set_episodes(&mut self, episodes: Episodes) {
        self.episodes = episodes;
    }

    /// The generator's state (checkpoints).
    pub fn rng_state(&self) -> u64 {
        self.rng.state()
    }

    /// Goals, agent collisions, off-road and recording ends since the last call.
    pub fn take_counts(&mut self) -> [u64; 4] {
        std::mem::take(&mut self.counts)
    }

    /// Restart every environment with the generator at `state` (resuming a checkpoint).
    pub fn restart_all(&mut self, state: u64) -> anyhow::Result<()> {
        self.rng = SplitMix64::from_state(state);
        for e in 0..self.steps.len() {
            self.restart(e)?;
        }
        Ok(())
    }

    fn restart(&mut self, e: usize) -> anyhow::Result<()> {
        self.steps[e] = 0;
        self.episodes_started += 1;
        let rec = Arc::clone(self.batch.envs()[e].recording());
        let slots = self.batch.slots();
        let (frame, ids) = match self.episodes {
            Episodes::Full => {
                let (t, _) = self.tracks[self.rng.below(self.tracks.len())];
                (rec.tracks[t].first_frame, vec![rec.tracks[t].id])
            }
            // uniform over expert states that have a next state
            Episodes::Horizon(_) => {
                let (t, frame) = self.random_state();
                (frame, vec![rec.tracks[t].id])
            }
            // a frame at a random expert state, then that vehicle and others present
            Episodes::Shared { agents, .. } => {
                let (t, frame) = self.random_state();
                let id = rec.tracks[t].id;
                let mut present: Vec<u32> = rec
                    .active(frame)
                    .iter()
                    .map(|&i| &rec.tracks[i as usize])
                    .filter(|t| t.class.is_vehicle() && t.id != id && t.last_frame() > frame)
                    .map(|t| t.id)
                    .collect();
                let want = agents.clamp(1, slots);
                let mut ids = vec![id];
                while ids.len() < want && !present.is_empty() {
                    ids.push(present.swap_remove(self.rng.below(present.len())));
                }
                (frame, ids)
            }
        };
        self.batch.envs_mut()[e].reset(frame, &Control::Tracks(ids))?;
        Ok(())
    }

    /// A uniformly drawn expert state that has a next state: (track index, frame).
    fn random_state(&mut self) -> (usize, u32) {
        let total = *self.cumulative.last().expect("non-empty");
        let pick = self.rng.below(total);
        let k = self.cumulative.partition_point(|&c| c <= pick);
        let before = if k == 0 { 0 } else { self.cumulative[k - 1] };
        let t = self.tracks[k].0;
        (t, self.batch.envs()[0].recording().tracks[t].first_frame + (pick - before) as u32)
    }
}

impl VecEnv for SimVecEnv {
    fn rows(&self) -> usize {
        self.batch.rows()
    }

    fn obs_len(&self) -> usize {
        self.batch.layout().len()
    }

    fn shield(&self) -> Option<crate::sim::shield::Shield> {
        crate::sim::shield::Shield::of(self.batch.layout())
    }

    fn observe(&mut self, obs: &mut [f32], active: &mut [bool]) {
        self.batch.observe(obs);
        let slots = self.batch.slots();
        for (e, env) in self.batch.envs().iter().enumerate() {
            for k in 0..slots {
                active[e * slots + k] = env.slot_track(k).is_some();
            }
        }
    }

    fn step(
        &mut self,
        actions: &[[f64; 2]],
        outcome: &mut [Outcome],
        reward: &mut [f32],
        boot: &mut [f32],
    ) -> anyhow::Result<()> {
        let slots = self.batch.slots();
        let len = self.batch.layout().len();
        let was: Vec<bool> =
            self.batch.envs().iter().flat_map(|env| (0..slots).map(move |k| env.slot_track(k).is_some())).collect();
        self.batch.observe(&mut self.before);
        self.batch.step(actions, &mut self.info, &mut self.after)?;
        reward.iter_mut().for_each(|r| *r = 0.0);
        for e in 0..self.steps.len() {
            self.steps[e] += 1;
            let cut = match self.episodes {
                Episodes::Full => false,
                Episodes::Horizon(h) => self.steps[e] >= h,
                Episodes::Shared { max_steps, .. } => self.steps[e] >= max_steps,
            };
            let mut any_left = false;
            for k in 0..slots {
                let row = e * slots + k;
                let i = self.info[row];
                outcome[row] = if !was[row] {
                    Outcome::Idle
                } else if i.done && i.goal && !i.collided_agent && !i.offroad && !i.timeout && !self.goal_terminal {
                    self.counts[0] += 1;
                    boot[row * len..(row + 1) * len].copy_from_slice(&self.before[row * len..(row + 1) * len]);
                    Outcome::Truncated
                } else if i.done {
                    let p = self.penalties;
                    reward[row] =
                        -(if i.collided_agent { p.collision } else { 0.0 } + if i.offroad { p.offroad } else { 0.0 });
                    self.counts[0] += i.goal as u64;
                    self.counts[1] += i.collided_agent as u64;
                    self.counts[2] += i.offroad as u64;
                    self.counts[3] += i.timeout as u64;
                    Outcome::Terminal
                } else if cut {
                    boot[row * len..(row + 1) * len].copy_from_slice(&self.after[row * len..(row + 1) * len]);
                    Outcome::Truncated
                } else {
                    any_left = true;
                    Outcome::Continue
                };
            }
            if !any_left {
                self.restart(e)?;
            }
        }
        Ok(())
    }
}

/// Expert observations (flat, `n × obs_len`) and their actions.
pub type Pairs = (Vec<f32>, Vec<[f64; 2]>);

/// How behaviour cloning's pairs are perturbed (DART-style noise injection): each vehicle track
/// is replayed with Gaussian noise of `noise_m` metres (per component) added to the executed
/// displacement, so the replay drifts from the recording as a policy would; each pair's label
/// is the recorded step plus a correction of `1 / correct_steps` of the current offset from the
/// recorded position (in the agent's frame), so the policy learns to return to where the expert
/// drove rather than to continue a mistake. Without noise the labels are the expert's steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturbation {
    /// Standard deviation of the executed displacement's noise, metres per step.
    pub noise_m: f64,
    /// Steps over which a label corrects the offset from the recording.
    pub correct_steps: f64,
    /// Seed of the noise.
    pub seed: u64,
}

/// The expert's pairs: every vehicle track of the recording replayed in the simulator by its own
/// actions from its first frame, one (observation, action) per step, every `stride`-th kept.
pub fn expert_pairs(
    scene: &Arc<SceneIndex>,
    rec: &Arc<Recording>,
    routes: &Arc<Routes>,
    cfg: SimConfig,
    stride: usize,
) -> anyhow::Result<Pairs> {
    replayed_pairs(scene, rec, routes, cfg, stride, None)
}

/// Behaviour cloning's pairs under a [`Perturbation`] (every `stride`-th step kept).
pub fn perturbed_pairs(
    scene: &Arc<SceneIndex>,
    rec: &Arc<Recording>,
    routes: &Arc<Routes>,
    cfg: SimConfig,
    stride: usize,
    p: Perturbation,
) -> anyhow::Result<Pairs> {
    replayed_pairs(scene, rec, routes, cfg, stride, Some(p))
}

/// Every vehicle track replayed from its first frame, exactly by the expert's actions (`None`)
/// or perturbed.
fn replayed_pairs(
    scene: &Arc<SceneIndex>,
    rec: &Arc<Recording>,
    routes: &Arc<Routes>,
    cfg: SimConfig,
    stride: usize,
    perturb: Option<Perturbation>,
) -> anyhow::Result<Pairs> {
    let tracks = vehicle_tracks(rec);
    let stride = stride.max(1);
    let parts: Vec<anyhow::Result<Pairs>> = tracks
        .par_iter()
        .map(|&(t, _)| {
            let seed = perturb.map_or(0, |p| p.seed);
            let mut rng = SplitMix64::new(seed ^ (t as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let mut env = Env::new(scene.clone(), rec.clone(), cfg, 1);
            env.set_routes(routes.clone());
            let track = &rec.tracks[t];
            env.reset(track.first_frame, &Control::Tracks(vec![track.id]))?;
            let len = env.layout().len();
            let (mut obs, mut acts) = (Vec::new(), Vec::new());
            let mut row = vec![0.0f32; len];
            let mut info = [StepInfo::default()];
            let mut n = 0usize;
            while let (Some(full), Some(s), Some(now)) =
                (env.expert_action(0), env.slot_state(0), track.at(env.frame()).copied())
            {
                let (label, act) = match perturb {
                    None => (full, full),
                    Some(p) => {
                        // expert_action corrects the whole offset in one step; keep 1/k of it
                        let k = p.correct_steps.max(1.0);
                        let (sn, cs) = s.psi.sin_cos();
                        let (ox, oy) = (now.x - s.x, now.y - s.y);
                        let off = [cs * ox + sn * oy, -sn * ox + cs * oy];
                        let label = [full[0] - (1.0 - 1.0 / k) * off[0], full[1] - (1.0 - 1.0 / k) * off[1]];
                        (label, [label[0] + p.noise_m * rng.normal(), label[1] + p.noise_m * rng.normal()])
                    }
                };
                if n % stride == 0 {
                    env.observe(0, &mut row);
                    obs.extend_from_slice(&row);
                    acts.push(label);
                }
                n += 1;
                env.step(&[act], &mut info)?;
                if info[0].done {
                    break;
                }
            }
            Ok((obs, acts))
        })
        .collect();
    let (mut obs, mut acts) = (Vec::new(), Vec::new());
    for part in parts {
        let (o, a) = part?;
        obs.extend(o);
        acts.extend(a);
    }
    Ok((obs, acts))
}
