//! `vibe-train train`: one algorithm, one seed, one run — BC, GAIL, PS-GAIL or Horizon GAIL —
//! with checkpoints, exact resume, a per-epoch metrics file and a progress bar.
//!
//! Every random choice comes from seeded generators whose states are checkpointed (episode
//! starts, action noise, minibatch order, discriminator sampling); libtorch's own generator only
//! initialises the weights. At every checkpoint the running episodes are restarted from the saved
//! generator state, in an uninterrupted run exactly as in a resumed one, so a run killed and
//! resumed ends with the same weights as one that was not.
//!
//! Output folder: `metrics.jsonl` (one line per epoch), `checkpoint/` (the latest checkpoint),
//! `snapshots/policy_eNNNNN.ot` (the policy at every checkpoint, for model selection),
//! `policy.ot` (final policy weights), `policy.onnx` + `policy.json` (the exported policy and its
//! sidecar), `layout.json` (the observation layout), `config.toml` (the configuration used),
//! `summary.json` (written by the command).

use super::adam::Adam;
use super::config::{Algorithm, DiscConfig, TrainConfig};
use super::env::{expert_pairs, perturbed_pairs, Episodes, Penalties, Perturbation, SimVecEnv};
use super::net::{matrix, values, Critic, Discriminator, Policy, Shape};
use super::ppo::{self, VecEnv};
use crate::sim::record::Recording;
use crate::sim::routes::Routes;
use crate::sim::world::SceneIndex;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;
use tch::{Device, Kind, Tensor};
use vibe_shared::rng::SplitMix64;

/// One epoch's line of `metrics.jsonl`.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct EpochMetrics {
    /// Epoch, from 0.
    pub epoch: usize,
    /// Algorithm name.
    pub algorithm: String,
    /// Seed of the run.
    pub seed: u64,
    /// Environment interactions (BC: expert samples) so far.
    pub interactions: u64,
    /// Horizon H (Horizon GAIL), 0 otherwise.
    pub horizon: usize,
    /// Controlled agents per episode (PS-GAIL), 1 otherwise.
    pub agents: usize,
    /// Mean reward −log D of the rollout (GAIL variants).
    pub mean_reward: f64,
    /// Discriminator accuracy on policy pairs.
    pub disc_acc_policy: f64,
    /// Discriminator accuracy on expert pairs.
    pub disc_acc_expert: f64,
    /// Discriminator loss.
    pub disc_loss: f64,
    /// PPO clipped surrogate loss.
    pub policy_loss: f64,
    /// PPO value loss.
    pub value_loss: f64,
    /// Policy entropy.
    pub entropy: f64,
    /// Fraction of PPO ratios clipped.
    pub clip_fraction: f64,
    /// BC: mean squared error of the displacement, m² (GAIL variants: of the PPO loss's
    /// behaviour-cloning term, when `ppo.bc_coef` > 0).
    pub bc_mse: f64,
    /// GAIL variants, epoch 0: the mean squared displacement error of the last behaviour-cloning
    /// pretraining epoch (`ppo.bc_pretrain_epochs`), m².
    #[serde(default)]
    pub bc_pretrain_mse: f64,
    /// Episodes that ended in the epoch.
    pub episodes: u64,
    /// Of the steps that ended an agent: goals reached, agent collisions, off-road, recording ends.
    pub goals: u64,
    /// Agent collisions.
    pub collisions: u64,
    /// Off-road ends.
    pub offroad: u64,
    /// Recording ends.
    pub timeouts: u64,
    /// Wall seconds of the epoch.
    pub seconds: f64,
    /// Of which collecting the rollout (simulator and policy forward passes).
    pub rollout_s: f64,
    /// Of which the discriminator (rewards and its updates).
    pub disc_s: f64,
    /// Of which the PPO (or BC) update.
    pub update_s: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
struct State {
    algorithm: Algorithm,
    seed: u64,
    /// Epochs done.
    epoch: usize,
    interactions: u64,
    env_rng: u64,
    ppo_rng: u64,
    disc_rng: u64,
}

/// What a run needs besides its configuration.
#[derive(Debug, Clone)]
pub struct TrainRequest {
    /// The algorithm.
    pub algorithm: Algorithm,
    /// The seed.
    pub seed: u64,
    /// The scene, indexed.
    pub scene: Arc<SceneIndex>,
    /// The training split.
    pub train: Arc<Recording>,
    /// Output folder.
    pub out: PathBuf,
    /// Continue from the checkpoint in `out`.
    pub resume: bool,
    /// The device.
    pub device: Device,
    /// Stop after this many epochs in this process (tests of resume; `None`: run to the end).
    pub stop_after: Option<usize>,
    /// Show a progress bar.
    pub progress: bool,
    /// Start the policy (weights and observation normaliser) from this earlier run's final
    /// `policy.ot` instead of `[ppo] bc_pretrain_epochs` of behaviour cloning: the GAIL variants of
    /// one comparison can share one BC run. The run must have the same observation layout, routes
    /// and network. Ignored on resume (the checkpoint holds the weights).
    pub init_from: Option<PathBuf>,
}

/// The result of a run.
#[derive(Debug)]
pub struct Trained {
    /// The policy.
    pub policy: Policy,
    /// Epochs done.
    pub epochs: usize,
    /// Interactions done.
    pub interactions: u64,
    /// Seconds of this process's training.
    pub seconds: f64,
    /// The metrics of this process's epochs.
    pub metrics: Vec<EpochMetrics>,
    /// The routes of the observation (learnt from the training split).
    pub routes: Arc<Routes>,
}

struct Nets {
    policy: Policy,
    critic: Critic,
    disc: Discriminator,
    popt: Adam,
    copt: Adam,
    dopt: Adam,
}

impl Nets {
    fn new(shape: Shape, cfg: &TrainConfig, plan: &Plan, device: Device) -> Self {
        let policy = Policy::new(shape, &cfg.net, device);
        let critic = Critic::new(shape, &cfg.net, device);
        let disc = Discriminator::new(shape, &cfg.net, device);
        let popt = Adam::new(&policy.vs, plan.policy_lr);
        let copt = Adam::new(&critic.vs, cfg.ppo.lr);
        let dopt = Adam::new(&disc.vs, plan.disc.lr);
        Self { policy, critic, disc, popt, copt, dopt }
    }

    fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        super::net::save_vars(&self.policy.vs, dir.join("policy.ot"))?;
        super::net::save_vars(&self.critic.vs, dir.join("critic.ot"))?;
        super::net::save_vars(&self.disc.vs, dir.join("disc.ot"))?;
        self.popt.save(&dir.join("adam_policy.ot"))?;
        self.copt.save(&dir.join("adam_critic.ot"))?;
        self.dopt.save(&dir.join("adam_disc.ot"))?;
        Ok(())
    }

    fn load(&mut self, dir: &Path) -> Result<()> {
        let ctx = |f: &str| format!("loading {}", dir.join(f).display());
        self.policy.vs.load(dir.join("policy.ot")).with_context(|| ctx("policy.ot"))?;
        self.critic.vs.load(dir.join("critic.ot")).with_context(|| ctx("critic.ot"))?;
        self.disc.vs.load(dir.join("disc.ot")).with_context(|| ctx("disc.ot"))?;
        self.popt.load(&dir.join("adam_policy.ot")).with_context(|| ctx("adam_policy.ot"))?;
        self.copt.load(&dir.join("adam_critic.ot")).with_context(|| ctx("adam_critic.ot"))?;
        self.dopt.load(&dir.join("adam_disc.ot")).with_context(|| ctx("adam_disc.ot"))?;
        Ok(())
    }
}

/// One algorithm's plan: everything in which the four differ, chosen once from the
/// configuration, so the training loop itself has no case per algorithm. BC has no episodes and
/// no discriminator; the three GAIL variants share the PPO core and differ in their episodes
/// (their curricula), discriminator settings, slots and GAE λ.
#[derive(Debug, Clone, Copy)]
struct Plan {
    /// `None`: BC (no simulator).
    adversarial: Option<Adversarial>,
    policy_lr: f64,
    disc: DiscConfig,
}

#[derive(Debug, Clone, Copy)]
struct Adversarial {
    slots: usize,
    gae_lambda: f64,
    curriculum: Curriculum,
}

#[derive(Debug, Clone, Copy)]
enum Curriculum {
    /// GAIL: whole trajectories.
    Full,
    /// Horizon GAIL: H grows by one every `every` epochs from `start`, up to `max` (0: none).
    Horizon { start: usize, every: usize, max: usize },
    /// PS-GAIL: controlled agents grow by one every `every` epochs from `start` up to `max`.
    Shared { start: usize, every: usize, max: usize, max_steps: usize },
}

impl Plan {
    fn of(cfg: &TrainConfig, alg: Algorithm) -> Self {
        let gail = |disc: DiscConfig, slots: usize, gae_lambda: f64, curriculum: Curriculum| Self {
            adversarial: Some(Adversarial { slots, gae_lambda, curriculum }),
            policy_lr: cfg.ppo.lr,
            disc,
        };
        match alg {
            Algorithm::Bc => Self { adversarial: None, policy_lr: cfg.bc.lr, disc: cfg.gail.disc },
            Algorithm::Gail => gail(cfg.gail.disc, 1, cfg.ppo.gae_lambda, Curriculum::Full),
            Algorithm::HorizonGail => {
                let h = &cfg.horizon_gail;
                let curriculum =
                    Curriculum::Horizon { start: h.horizon_start, every: h.horizon_every, max: h.horizon_max };
                gail(h.disc, 1, h.gae_lambda, curriculum)
            }
            Algorithm::PsGail => {
                let p = &cfg.ps_gail;
                let curriculum = Curriculum::Shared {
                    start: p.agents_start,
                    every: p.agents_every,
                    max: p.agents_max,
                    max_steps: p.max_steps,
                };
                gail(p.disc, p.agents_max, cfg.ppo.gae_lambda, curriculum)
            }
        }
    }
}

impl Curriculum {
    fn at(self, epoch: usize) -> Episodes {
        match self {
            Self::Full => Episodes::Full,
            Self::Horizon { start, every, max } => {
                let h = start + epoch / every.max(1);
                Episodes::Horizon(if max > 0 { h.min(max) } else { h })
            }
            Self::Shared { start, every, max, max_steps } => {
                Episodes::Shared { agents: (start + epoch / every.max(1)).min(max), max_steps }
            }
        }
    }
}

/// The episode rule of an algorithm at an epoch (its curriculum; BC and GAIL: whole
/// trajectories).
pub fn episodes_at(cfg: &TrainConfig, alg: Algorithm, epoch: usize) -> Episodes {
    Plan::of(cfg, alg).adversarial.map_or(Episodes::Full, |a| a.curriculum.at(epoch))
}

/// The expert's pairs as tensors.
struct Expert {
    x: Tensor,
    a: Tensor,
    n: usize,
}

/// Where an observation holds its own-motion cues ([`BcConfig::ego_dropout`](super::config::BcConfig)).
#[derive(Debug, Clone, Copy)]
struct EgoCues {
    /// Fraction of samples erased.
    p: f64,
    /// Index of the speed scalar.
    speed: usize,
    /// Values per scan, scans stacked (oldest first), values of a scan's static channels
    /// (road edge, crosswalk: the first two, channel-major).
    scan: usize,
    stack: usize,
    statics: usize,
}

impl EgoCues {
    fn of(layout: &crate::sim::obs::ObsLayout, p: f64) -> Option<Self> {
        let speed = crate::sim::obs::SCALARS.iter().position(|(n, _)| *n == "speed")?;
        (p > 0.0).then(|| EgoCues {
            p,
            speed: layout.lidar_len() + speed,
            scan: layout.scan_len(),
            stack: layout.stack,
            statics: 2 * layout.lidar.beams,
        })
    }

    /// Erase the cues of a fraction `p` of the rows of `x` (raw observations, a fresh copy).
    fn apply(&self, x: &mut Tensor, rng: &mut SplitMix64) {
        let b = x.size()[0] as usize;
        let keep: Vec<f32> = (0..b).map(|_| if rng.uniform() < self.p { 0.0 } else { 1.0 }).collect();
        let keep = Tensor::from_slice(&keep).to_device(x.device()).unsqueeze(1);
        let erase = keep.ones_like() - &keep;
        let newest = x.narrow(1, ((self.stack - 1) * self.scan) as i64, self.statics as i64).copy();
        for k in 0..self.stack.saturating_sub(1) {
            let mut old = x.narrow(1, (k * self.scan) as i64, self.statics as i64);
            let mixed = &old * &keep + &newest * &erase;
            old.copy_(&mixed);
        }
        let mut speed = x.narrow(1, self.speed as i64, 1);
        let zeroed = &speed * &keep;
        speed.copy_(&zeroed);
    }
}

/// `samples` expert samples of behaviour cloning in minibatches; the mean squared displacement
/// error (per displacement, m²).
fn bc_steps(
    nets: &mut Nets,
    expert: &Expert,
    samples: usize,
    cfg: &TrainConfig,
    ego: Option<EgoCues>,
    rng: &mut SplitMix64,
) -> f64 {
    let device = nets.policy.vs.device();
    let (mut mse, mut batches) = (0.0, 0.0);
    let mut left = samples;
    while left > 0 {
        let b = left.min(cfg.bc.minibatch.max(1));
        left -= b;
        let ix: Vec<i64> = (0..b).map(|_| rng.below(expert.n) as i64).collect();
        let ix = Tensor::from_slice(&ix).to_device(device);
        let mut xb = expert.x.index_select(0, &ix);
        if let Some(e) = ego {
            e.apply(&mut xb, rng);
        }
        let xn = nets.policy.norm.apply(&xb);
        let loss = (nets.policy.mean(&xn) - expert.a.index_select(0, &ix)).square().mean(Kind::Float);
        nets.popt.zero_grad();
        loss.backward();
        nets.popt.clip_grad_norm(cfg.ppo.max_grad_norm.max(1.0));
        nets.popt.step();
        mse += loss.double_value(&[]) * 2.0; // per displacement (2 values)
        batches += 1.0;
    }
    mse / f64::max(batches, 1.0)
}

/// One adversarial epoch: a rollout, rewards −log D, the discriminator's steps, the PPO update.
#[allow(clippy::too_many_arguments)]
fn gail_epoch(
    nets: &mut Nets,
    env: &mut SimVecEnv,
    expert: &Expert,
    bc: &Expert,
    plan: &Plan,
    adv: &Adversarial,
    cfg: &TrainConfig,
    rngs: (&mut SplitMix64, &mut SplitMix64),
    m: &mut EpochMetrics,
) -> Result<u64> {
    let (ppo_rng, disc_rng) = rngs;
    let device = nets.policy.vs.device();
    let dcfg = plan.disc;
    let t_roll = Instant::now();
    let mut rollout = ppo::collect(
        env as &mut dyn VecEnv,
        &mut nets.policy,
        &nets.critic,
        cfg.run.interactions_per_epoch,
        true,
        ppo_rng,
    )?;
    m.rollout_s = t_roll.elapsed().as_secs_f64();
    let t_disc = Instant::now();
    let n = rollout.len();
    let len = rollout.obs_len;
    let x = matrix(&rollout.obs, len, device);
    let xn = nets.policy.norm.apply(&x);
    let a = matrix(&rollout.action.iter().flat_map(|a| [a[0] as f32, a[1] as f32]).collect::<Vec<_>>(), 2, device);
    // reward −log D(s, a) with D the probability of "policy": softplus(−logit)
    let logits = tch::no_grad(|| nets.disc.logit(&xn, &a));
    let rewards = values(&(-&logits).softplus().clamp(0.0, dcfg.reward_clip));
    // plus the environment's own (the penalties of reward augmentation; 0 without them)
    for (r, d) in rollout.reward.iter_mut().zip(&rewards) {
        *r += d;
    }
    m.mean_reward = rewards.iter().map(|&r| r as f64).sum::<f64>() / n.max(1) as f64;
    // the discriminator: policy pairs labelled 1, expert pairs 0
    let (mut dl, mut accp, mut acce) = (0.0, 0.0, 0.0);
    for _ in 0..dcfg.steps {
        let b = dcfg.minibatch.min(n).max(1);
        let pi: Vec<i64> = (0..b).map(|_| disc_rng.below(n) as i64).collect();
        let ei: Vec<i64> = (0..b).map(|_| disc_rng.below(expert.n) as i64).collect();
        let pi = Tensor::from_slice(&pi).to_device(device);
        let ei = Tensor::from_slice(&ei).to_device(device);
        let lp = nets.disc.logit(&xn.index_select(0, &pi), &a.index_select(0, &pi));
        let xe = nets.policy.norm.apply(&expert.x.index_select(0, &ei));
        let le = nets.disc.logit(&xe, &expert.a.index_select(0, &ei));
        let loss = lp.binary_cross_entropy_with_logits::<Tensor>(&lp.ones_like(), None, None, tch::Reduction::Mean)
            + le.binary_cross_entropy_with_logits::<Tensor>(&le.zeros_like(), None, None, tch::Reduction::Mean);
        nets.dopt.zero_grad();
        loss.backward();
        nets.dopt.clip_grad_norm(cfg.ppo.max_grad_norm.max(1.0));
        nets.dopt.step();
        dl += loss.double_value(&[]);
        accp += lp.gt(0.0).to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
        acce += le.le(0.0).to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
    }
    let steps = dcfg.steps.max(1) as f64;
    (m.disc_loss, m.disc_acc_policy, m.disc_acc_expert) = (dl / steps, accp / steps, acce / steps);
    m.disc_s = t_disc.elapsed().as_secs_f64();
    let t_upd = Instant::now();
    let (advantage, ret) = ppo::advantages(&rollout, cfg.ppo.gamma, adv.gae_lambda);
    let u = ppo::update(
        &nets.policy,
        &nets.critic,
        &mut nets.popt,
        &mut nets.copt,
        &rollout,
        &advantage,
        &ret,
        &cfg.ppo,
        Some((&bc.x, &bc.a)),
        ppo_rng,
    );
    (m.policy_loss, m.value_loss, m.entropy, m.clip_fraction, m.bc_mse) =
        (u.policy_loss, u.value_loss, u.entropy, u.clip_fraction, u.bc_mse);
    m.update_s = t_upd.elapsed().as_secs_f64();
    m.episodes = rollout.episode_ends().0 as u64;
    [m.goals, m.collisions, m.offroad, m.timeouts] = env.take_counts();
    Ok(n as u64)
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(vibe_shared::output::write_atomic(path, bytes)?)
}

/// Load `run`'s final policy into `policy`, after checking that `run` was trained on the same
/// observation layout and routes (`layout.json`, `routes.json`); the network's shape is checked by
/// the load itself. The shield may differ (it acts after the network, on the same observation).
fn init_policy(policy: &mut Policy, run: &Path, layout: &crate::sim::obs::ObsLayout, routes: &Routes) -> Result<()> {
    // compared as written (text): a float read back may differ in its last bit
    let same = |name: &str, ours: &[String], what: &str| -> Result<()> {
        let path = run.join(name);
        let theirs = std::fs::read_to_string(&path).with_context(|| {
            format!("--init-from: reading {} (is {} a training run?)", path.display(), run.display())
        })?;
        anyhow::ensure!(ours.contains(&theirs), "--init-from: {} holds {what}", path.display());
        Ok(())
    };
    let either: Vec<String> = [false, true]
        .into_iter()
        .map(|shield| serde_json::to_string_pretty(&crate::sim::obs::ObsLayout { shield, ..layout.clone() }))
        .collect::<Result<_, _>>()?;
    same("layout.json", &either, "another observation layout than this scene and data give")?;
    if !layout.route_ahead_m.is_empty() {
        same(
            "routes.json",
            &[serde_json::to_string(&routes.to_file())?],
            "other routes than this training split gives (another scene or split?)",
        )?;
    }
    let weights = run.join("policy.ot");
    policy
        .vs
        .load(&weights)
        .with_context(|| format!("--init-from: loading {} (another [net] configuration?)", weights.display()))?;
    Ok(())
}

/// Train one run. Resuming reads `out/checkpoint` and continues the metrics file.
pub fn train(cfg: &TrainConfig, req: &TrainRequest) -> Result<Trained> {
    let alg = req.algorithm;
    let plan = Plan::of(cfg, alg);
    tch::set_num_threads(cfg.run.torch_threads.max(1));
    std::fs::create_dir_all(&req.out).with_context(|| format!("creating {}", req.out.display()))?;
    let sim_cfg = cfg.sim.sim_config();
    let probe = crate::sim::world::Env::new(req.scene.clone(), req.train.clone(), sim_cfg, 1);
    let layout = probe.layout().clone();
    drop(probe);
    let shape = Shape::of(&layout);
    let len = layout.len();
    // the routes of the observation's waypoints, from the training split (deterministic, so a
    // resumed run learns the same)
    let routes = Arc::new(if sim_cfg.route {
        Routes::learn(&req.scene, &req.train, sim_cfg.exit_match_m)
    } else {
        Routes::none()
    });

    // the expert's pairs, thinned to the configured maximum
    let total_steps: usize = super::env::vehicle_tracks(&req.train).iter().map(|&(_, n)| n - 1).sum();
    let stride = total_steps.div_ceil(cfg.run.max_expert_pairs.max(1)).max(1);
    let (expert_obs, expert_act) = expert_pairs(&req.scene, &req.train, &routes, sim_cfg, stride)?;
    anyhow::ensure!(!expert_act.is_empty(), "the training data gives no expert pairs (no vehicle moves)");
    let device = req.device;
    let tensors = |obs: &[f32], act: &[[f64; 2]]| Expert {
        x: matrix(obs, len, device),
        a: matrix(&act.iter().flat_map(|a| [a[0] as f32, a[1] as f32]).collect::<Vec<_>>(), 2, device),
        n: act.len(),
    };
    let expert = tensors(&expert_obs, &expert_act);
    // behaviour cloning's pairs: the expert's, or perturbed ones (DART) when configured
    let perturbed = if cfg.bc.noise_m > 0.0 {
        let p = Perturbation { noise_m: cfg.bc.noise_m, correct_steps: cfg.bc.correct_steps, seed: req.seed ^ 0xDA27 };
        let (o, a) = perturbed_pairs(&req.scene, &req.train, &routes, sim_cfg, stride, p)?;
        anyhow::ensure!(!a.is_empty(), "the perturbed replay gives no pairs");
        Some(tensors(&o, &a))
    } else {
        None
    };
    drop((expert_obs, expert_act));
    let bc_pairs = perturbed.as_ref().unwrap_or(&expert);
    let ego = EgoCues::of(&layout, cfg.bc.ego_dropout);

    let mut nets = super::net::seeded(req.seed, || Nets::new(shape, cfg, &plan, device));
    let ckpt = req.out.join("checkpoint");
    let metrics_path = req.out.join("metrics.jsonl");
    let mut state = State {
        algorithm: alg,
        seed: req.seed,
        epoch: 0,
        interactions: 0,
        env_rng: req.seed ^ 0x5EED_0001,
        ppo_rng: req.seed ^ 0x5EED_0002,
        disc_rng: req.seed ^ 0x5EED_0003,
    };
    if req.resume {
        super::checkpoint::settle(&ckpt)?;
        let text = std::fs::read_to_string(ckpt.join("state.json"))
            .with_context(|| format!("--resume: no checkpoint in {}", ckpt.display()))?;
        state = serde_json::from_str(&text).with_context(|| format!("{}", ckpt.join("state.json").display()))?;
        anyhow::ensure!(
            state.algorithm == alg && state.seed == req.seed,
            "--resume: the checkpoint in {} is {} seed {}, not {} seed {}",
            ckpt.display(),
            state.algorithm.name(),
            state.seed,
            alg.name(),
            req.seed
        );
        nets.load(&ckpt)?;
        // drop metric lines written after the checkpoint (a run killed between checkpoints)
        if let Ok(text) = std::fs::read_to_string(&metrics_path) {
            let kept: String = text
                .lines()
                .filter(|l| serde_json::from_str::<EpochMetrics>(l).is_ok_and(|m| m.epoch < state.epoch))
                .map(|l| format!("{l}\n"))
                .collect();
            write_atomic(&metrics_path, kept.as_bytes())?;
        }
    } else if let Some(init) = &req.init_from {
        init_policy(&mut nets.policy, init, &layout, &routes)?;
    } else {
        // start the normaliser from the expert's observations
        nets.policy.norm.update(&expert.x);
    }
    if !req.resume {
        // a fresh run in a used folder: nothing of the earlier run may pass for this one's (model
        // selection reads every snapshot in the folder)
        let _ = std::fs::remove_file(&metrics_path);
        for stale in [req.out.join("snapshots"), ckpt.clone(), ckpt.with_extension("new"), ckpt.with_extension("old")] {
            if stale.is_dir() {
                std::fs::remove_dir_all(&stale).with_context(|| format!("removing {}", stale.display()))?;
            }
        }
    }
    write_atomic(&req.out.join("config.toml"), toml::to_string(cfg).unwrap_or_default().as_bytes())?;
    write_atomic(&req.out.join("layout.json"), serde_json::to_string_pretty(&layout)?.as_bytes())?;
    routes.write(&req.out.join("routes.json"))?;

    let mut env = match plan.adversarial {
        None => None,
        Some(adv) => {
            let mut e = SimVecEnv::new(
                req.scene.clone(),
                req.train.clone(),
                sim_cfg,
                cfg.run.envs,
                adv.slots,
                adv.curriculum.at(state.epoch),
                state.env_rng,
            )?;
            e.set_routes(&routes);
            e.set_goal_terminal(cfg.ppo.goal_terminal);
            e.set_penalties(Penalties {
                collision: cfg.ppo.collision_penalty as f32,
                offroad: cfg.ppo.offroad_penalty as f32,
            });
            e.restart_all(state.env_rng)?;
            Some((e, adv))
        }
    };
    let mut ppo_rng = SplitMix64::from_state(state.ppo_rng);
    let mut disc_rng = SplitMix64::from_state(state.disc_rng);
    // the adversarial algorithms may start from behaviour cloning (not on resume: the
    // checkpoint holds the pretrained weights)
    let pretrain = if env.is_some() && !req.resume && req.init_from.is_none() { cfg.ppo.bc_pretrain_epochs } else { 0 };
    let mut pretrain_mse = None;
    for _ in 0..pretrain {
        pretrain_mse = Some(bc_steps(&mut nets, bc_pairs, cfg.run.interactions_per_epoch, cfg, ego, &mut ppo_rng));
    }
    let mut metrics_file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics_path)
        .with_context(|| format!("opening {}", metrics_path.display()))?;

    let end = cfg.run.epochs;
    let stop = req.stop_after.map_or(end, |n| (state.epoch + n).min(end));
    let bar = crate::cli::progress_bar(req.progress, end as u64, "epochs", alg.name());
    bar.set_position(state.epoch as u64);
    let started = Instant::now();
    let mut out_metrics = Vec::new();
    while state.epoch < stop {
        let t0 = Instant::now();
        let epoch = state.epoch;
        let mut m =
            EpochMetrics { epoch, algorithm: alg.name().into(), seed: req.seed, agents: 1, ..Default::default() };
        match &mut env {
            None => {
                // BC: `interactions_per_epoch` expert samples in minibatches
                m.bc_mse = bc_steps(&mut nets, bc_pairs, cfg.run.interactions_per_epoch, cfg, ego, &mut ppo_rng);
                m.update_s = t0.elapsed().as_secs_f64();
                state.interactions += cfg.run.interactions_per_epoch as u64;
            }
            Some((env, adv)) => {
                let episodes = adv.curriculum.at(epoch);
                env.set_episodes(episodes);
                match episodes {
                    Episodes::Horizon(h) => m.horizon = h,
                    Episodes::Shared { agents, .. } => m.agents = agents,
                    Episodes::Full => {}
                }
                if epoch == 0 {
                    if let Some(mse) = pretrain_mse {
                        m.bc_pretrain_mse = mse;
                    }
                }
                let adv = *adv;
                state.interactions += gail_epoch(
                    &mut nets,
                    env,
                    &expert,
                    bc_pairs,
                    &plan,
                    &adv,
                    cfg,
                    (&mut ppo_rng, &mut disc_rng),
                    &mut m,
                )?;
            }
        }
        state.epoch += 1;
        m.interactions = state.interactions;
        m.seconds = t0.elapsed().as_secs_f64();
        writeln!(metrics_file, "{}", serde_json::to_string(&m)?)
            .with_context(|| format!("writing {}", metrics_path.display()))?;
        bar.set_position(state.epoch as u64);
        bar.set_message(match alg {
            Algorithm::Bc => format!("mse {:.4} m²", m.bc_mse),
            _ => format!(
                "H {} agents {} reward {:.3} D acc {:.2}/{:.2} vloss {:.3}",
                m.horizon, m.agents, m.mean_reward, m.disc_acc_policy, m.disc_acc_expert, m.value_loss
            ),
        });
        out_metrics.push(m);
        if state.epoch % cfg.run.checkpoint_every.max(1) == 0 || state.epoch == end {
            if let Some((env, adv)) = &mut env {
                // episodes restart at every checkpoint: an uninterrupted run does what a resumed one does
                state.env_rng = env.rng_state();
                env.set_episodes(adv.curriculum.at(state.epoch));
                env.restart_all(state.env_rng)?;
            }
            state.ppo_rng = ppo_rng.state();
            state.disc_rng = disc_rng.state();
            // a policy snapshot per checkpoint, for model selection on the validation split
            let snaps = req.out.join("snapshots");
            std::fs::create_dir_all(&snaps).with_context(|| format!("creating {}", snaps.display()))?;
            super::net::save_vars(&nets.policy.vs, snaps.join(format!("policy_e{:05}.ot", state.epoch)))?;
            super::checkpoint::commit(&ckpt, |dir| {
                nets.save(dir)?;
                write_atomic(&dir.join("state.json"), serde_json::to_string_pretty(&state)?.as_bytes())?;
                Ok(())
            })?;
            metrics_file.sync_data().ok();
        }
    }
    bar.finish_and_clear();
    super::net::save_vars(&nets.policy.vs, req.out.join("policy.ot"))?;
    let from = super::export::Provenance { algorithm: alg.name(), seed: req.seed, epochs: state.epoch };
    super::export::write(&nets.policy, &layout, &routes, cfg.sim.rules(), &req.out.join("policy.onnx"), from)?;
    Ok(Trained {
        policy: nets.policy,
        epochs: state.epoch,
        interactions: state.interactions,
        seconds: started.elapsed().as_secs_f64(),
        metrics: out_metrics,
        routes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::lidar::LidarConfig;
    use crate::sim::obs::ObsLayout;

    /// Ego-motion dropout erases the speed and the older scans' static channels of the rows it
    /// draws, and nothing else; with a fraction of 0 it is off.
    #[test]
    fn ego_dropout_erases_the_own_motion_cues_only() {
        let layout = ObsLayout {
            lidar: LidarConfig { beams: 3, range: 30.0 },
            stack: 2,
            exit_ids: vec![1, 2],
            dt: 0.1,
            route_ahead_m: Vec::new(),
            motion: Default::default(),
            pace: false,
            pace_default_mps: None,
            path: false,
            path_priority: false,
            shield: false,
        };
        assert!(EgoCues::of(&layout, 0.0).is_none());
        let cues = EgoCues::of(&layout, 1.0).unwrap();
        let len = layout.len();
        let row: Vec<f32> = (0..len).map(|i| i as f32 + 1.0).collect();
        let mut x = Tensor::from_slice(&row).reshape([1, len as i64]);
        cues.apply(&mut x, &mut SplitMix64::new(1));
        let out: Vec<f32> = Vec::<f32>::try_from(x.reshape([-1])).unwrap();
        let scan = layout.scan_len();
        for (i, (&a, &b)) in out.iter().zip(&row).enumerate() {
            let expect = if i == cues.speed {
                0.0
            } else if i < 6 {
                // the first (older) scan's road-edge and crosswalk beams: the newest scan's
                row[scan + i]
            } else {
                b
            };
            assert_eq!(a, expect, "value {i}");
        }
    }
}
