//! One PPO core that every algorithm drives: rollouts over a vectorised environment, returns
//! that bootstrap from the critic where an episode is truncated (truncation is not termination),
//! GAE(λ), and the clipped-surrogate update with value loss, entropy bonus, gradient-norm
//! clipping and minibatch epochs.
//!
//! The environment is anything implementing [`VecEnv`]: rows of agents, each row either idle or
//! holding an agent that needs an action. The algorithms differ only in how an environment starts
//! and ends episodes (inside their `VecEnv`) and in where the reward comes from (the environment's
//! own, or a discriminator's, written over [`Rollout::reward`] before [`advantages`]).

use super::adam::Adam;
use super::net::{matrix, values, Critic, Policy};
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};
use vibe_shared::rng::SplitMix64;

/// How a row's step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Outcome {
    /// The row had no agent (no sample).
    #[default]
    Idle,
    /// The episode goes on; the row's next sample continues it.
    Continue,
    /// The episode ended for good (goal, collision): no value after it.
    Terminal,
    /// The episode was cut (a horizon, a step limit): its return bootstraps from the critic at
    /// the observation the environment wrote into the bootstrap buffer.
    Truncated,
}

/// Rows of agents stepped together.
pub trait VecEnv {
    /// Rows.
    fn rows(&self) -> usize;
    /// Values per observation.
    fn obs_len(&self) -> usize;
    /// The shield between the policy's actions and the agents' motion, if the layout has one
    /// ([`crate::sim::shield`]): the rollout steps with the shielded actions and keeps the sampled
    /// ones for the update (as an environment that clips its actions).
    fn shield(&self) -> Option<crate::sim::shield::Shield> {
        None
    }
    /// Write every row's observation (`rows × obs_len`) and whether it holds an agent.
    fn observe(&mut self, obs: &mut [f32], active: &mut [bool]);
    /// Apply the actions of the active rows. For each row: its outcome, its reward from the
    /// environment (0 where the reward comes from elsewhere), and for `Truncated` rows the
    /// observation after the step in `boot` (row-major like `obs`). Rows whose episode ended may be
    /// restarted by the environment before the next `observe`.
    fn step(
        &mut self,
        actions: &[[f64; 2]],
        outcome: &mut [Outcome],
        reward: &mut [f32],
        boot: &mut [f32],
    ) -> anyhow::Result<()>;
}

/// PPO settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Discount.
    pub gamma: f64,
    /// GAE λ (1 gives the plain n-step return up to the episode's end or cut).
    pub gae_lambda: f64,
    /// Surrogate clip range.
    pub clip: f64,
    /// Weight of the value loss.
    pub value_coef: f64,
    /// Weight of the entropy bonus.
    pub entropy_coef: f64,
    /// Adam learning rate (policy and critic).
    pub lr: f64,
    /// Largest global gradient norm.
    pub max_grad_norm: f64,
    /// Passes over each rollout.
    pub epochs: usize,
    /// Samples per minibatch.
    pub minibatch: usize,
    /// Epochs of behaviour cloning (each of `run.interactions_per_epoch` expert samples) before
    /// the first adversarial epoch (the policy starts from BC; 0: from its initialisation).
    pub bc_pretrain_epochs: usize,
    /// Weight of a behaviour-cloning loss (mean squared displacement error on as many expert
    /// pairs as each minibatch has samples) added to the PPO loss (0: none).
    pub bc_coef: f64,
    /// Reaching the goal ends the return (the behaviour before session 5, kept for the
    /// ablation); false: it bootstraps from the critic, no survival bias ([`super::env`]).
    pub goal_terminal: bool,
    /// Reward augmentation (RAIL): subtracted from the reward of a step that ends an episode by
    /// a collision with another agent (0: plain GAIL).
    pub collision_penalty: f64,
    /// The same for a step that leaves the road (0: plain GAIL).
    pub offroad_penalty: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            value_coef: 0.5,
            entropy_coef: 0.0,
            lr: 3e-4,
            max_grad_norm: 0.5,
            epochs: 4,
            minibatch: 256,
            bc_pretrain_epochs: 1000,
            bc_coef: 20.0,
            goal_terminal: false,
            collision_penalty: 0.0,
            offroad_penalty: 0.0,
        }
    }
}

/// The samples of one rollout, in collection order.
#[derive(Debug, Clone, Default)]
pub struct Rollout {
    /// Values per observation.
    pub obs_len: usize,
    /// Observations, `n × obs_len`.
    pub obs: Vec<f32>,
    /// Actions taken.
    pub action: Vec<[f64; 2]>,
    /// Log-probability of the action when taken.
    pub logp: Vec<f32>,
    /// Critic value of the observation.
    pub value: Vec<f32>,
    /// Reward of the step.
    pub reward: Vec<f32>,
    /// Index of the sample that continues this one's episode, if any.
    pub next: Vec<Option<usize>>,
    /// Value to bootstrap from where the episode was cut after this sample (0 otherwise).
    pub boot_value: Vec<f32>,
    /// How the step ended.
    pub outcome: Vec<Outcome>,
}

impl Rollout {
    /// Samples.
    pub fn len(&self) -> usize {
        self.logp.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.logp.is_empty()
    }

    /// Episodes that ended in the rollout, and how many of those ended as terminal.
    pub fn episode_ends(&self) -> (usize, usize) {
        let ends = self.outcome.iter().filter(|o| matches!(o, Outcome::Terminal | Outcome::Truncated)).count();
        (ends, self.outcome.iter().filter(|o| **o == Outcome::Terminal).count())
    }
}

/// Samples one Gaussian action per row from the policy, deterministic given the rng.
fn act(policy: &Policy, xn: &Tensor, rng: &mut SplitMix64, deterministic: bool) -> (Vec<[f64; 2]>, Tensor) {
    let mean = tch::no_grad(|| policy.mean(xn));
    let m = values(&mean);
    let std: Vec<f64> = values(&policy.log_std.exp()).into_iter().map(f64::from).collect();
    let acts: Vec<[f64; 2]> = m
        .chunks(2)
        .map(|mu| {
            if deterministic {
                [mu[0] as f64, mu[1] as f64]
            } else {
                [mu[0] as f64 + std[0] * rng.normal(), mu[1] as f64 + std[1] * rng.normal()]
            }
        })
        .collect();
    (acts, mean)
}

/// Critic values of the given rows of a row-major observation buffer (none for no rows).
fn row_values(
    policy: &Policy,
    critic: &Critic,
    buf: &[f32],
    len: usize,
    rows: impl Iterator<Item = usize>,
) -> Vec<f32> {
    let b: Vec<f32> = rows.flat_map(|i| buf[i * len..(i + 1) * len].iter().copied()).collect();
    if b.is_empty() {
        return Vec::new();
    }
    values(&tch::no_grad(|| critic.value(&policy.norm.apply(&matrix(&b, len, policy.vs.device())))))
}

/// Collect at least `min_samples` samples (whole steps over every row) with the policy.
pub fn collect(
    env: &mut dyn VecEnv,
    policy: &mut Policy,
    critic: &Critic,
    min_samples: usize,
    update_norm: bool,
    rng: &mut SplitMix64,
) -> anyhow::Result<Rollout> {
    let (rows, len) = (env.rows(), env.obs_len());
    let shield = env.shield();
    let device = policy.vs.device();
    let mut obs = vec![0.0f32; rows * len];
    let mut boot = vec![0.0f32; rows * len];
    let mut active = vec![false; rows];
    let mut outcome = vec![Outcome::Idle; rows];
    let mut reward = vec![0.0f32; rows];
    let mut actions = vec![[0.0; 2]; rows];
    let mut last: Vec<Option<usize>> = vec![None; rows];
    let mut r = Rollout { obs_len: len, ..Rollout::default() };
    let mut guard = 0usize;
    while r.len() < min_samples {
        env.observe(&mut obs, &mut active);
        let idx: Vec<usize> = (0..rows).filter(|&i| active[i]).collect();
        if idx.is_empty() {
            guard += 1;
            anyhow::ensure!(guard < 1000, "the environment has had no active agent for 1000 steps");
            env.step(&actions, &mut outcome, &mut reward, &mut boot)?;
            continue;
        }
        let batch: Vec<f32> = idx.iter().flat_map(|&i| obs[i * len..(i + 1) * len].iter().copied()).collect();
        let x = matrix(&batch, len, device);
        if update_norm {
            policy.norm.update(&x);
        }
        let xn = policy.norm.apply(&x);
        let (acts, mean) = act(policy, &xn, rng, false);
        let a = matrix(&acts.iter().flat_map(|a| [a[0] as f32, a[1] as f32]).collect::<Vec<_>>(), 2, device);
        let logp = values(&tch::no_grad(|| policy.log_prob(&mean, &a)));
        let value = values(&tch::no_grad(|| critic.value(&xn)));
        actions.iter_mut().for_each(|a| *a = [0.0; 2]);
        for (k, &i) in idx.iter().enumerate() {
            actions[i] = match &shield {
                Some(s) => s.apply(&batch[k * len..(k + 1) * len], acts[k]),
                None => acts[k],
            };
        }
        env.step(&actions, &mut outcome, &mut reward, &mut boot)?;
        let mut truncated = Vec::new();
        for (k, &i) in idx.iter().enumerate() {
            let s = r.len();
            if let Some(prev) = last[i] {
                r.next[prev] = Some(s);
            }
            r.obs.extend_from_slice(&batch[k * len..(k + 1) * len]);
            r.action.push(acts[k]);
            r.logp.push(logp[k]);
            r.value.push(value[k]);
            r.reward.push(reward[i]);
            r.next.push(None);
            r.boot_value.push(0.0);
            let o = if outcome[i] == Outcome::Idle { Outcome::Terminal } else { outcome[i] };
            r.outcome.push(o);
            last[i] = (o == Outcome::Continue).then_some(s);
            if o == Outcome::Truncated {
                truncated.push((s, i));
            }
        }
        for (&(s, _), v) in truncated.iter().zip(row_values(policy, critic, &boot, len, truncated.iter().map(|t| t.1)))
        {
            r.boot_value[s] = v;
        }
    }
    // episodes still running at the end of the rollout are cut here: bootstrap from their next
    // observation
    env.observe(&mut obs, &mut active);
    let open: Vec<(usize, usize)> = (0..rows).filter_map(|i| last[i].map(|s| (s, i))).collect();
    for (&(s, _), v) in open.iter().zip(row_values(policy, critic, &obs, len, open.iter().map(|o| o.1))) {
        r.outcome[s] = Outcome::Truncated;
        r.boot_value[s] = v;
    }
    Ok(r)
}

/// Advantages and returns of a rollout: GAE(λ) over each episode's chain of samples, with the
/// critic's value at a cut (truncated) end and nothing after a terminal one. With λ = 1 the
/// return is the n-step return to the episode's end or cut.
pub fn advantages(r: &Rollout, gamma: f64, lambda: f64) -> (Vec<f64>, Vec<f64>) {
    let n = r.len();
    let mut adv = vec![0.0; n];
    for i in (0..n).rev() {
        let v = r.value[i] as f64;
        let rew = r.reward[i] as f64;
        adv[i] = match (r.next[i], r.outcome[i]) {
            (Some(j), _) => rew + gamma * r.value[j] as f64 - v + gamma * lambda * adv[j],
            (None, Outcome::Truncated) => rew + gamma * r.boot_value[i] as f64 - v,
            (None, _) => rew - v,
        };
    }
    let ret = adv.iter().zip(&r.value).map(|(a, v)| a + *v as f64).collect();
    (adv, ret)
}

/// Losses of one update, averaged over its minibatches.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct UpdateStats {
    /// Clipped surrogate loss.
    pub policy_loss: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Policy entropy.
    pub entropy: f64,
    /// Fraction of samples whose ratio was clipped.
    pub clip_fraction: f64,
    /// The behaviour-cloning term's mean squared displacement error (0 without it), m².
    pub bc_mse: f64,
}

/// The PPO update: `cfg.epochs` passes over the rollout in shuffled minibatches.
#[allow(clippy::too_many_arguments)]
pub fn update(
    policy: &Policy,
    critic: &Critic,
    popt: &mut Adam,
    copt: &mut Adam,
    r: &Rollout,
    adv: &[f64],
    ret: &[f64],
    cfg: &PpoConfig,
    expert: Option<(&Tensor, &Tensor)>,
    rng: &mut SplitMix64,
) -> UpdateStats {
    let n = r.len();
    if n == 0 {
        return UpdateStats::default();
    }
    let device = policy.vs.device();
    let mean = adv.iter().sum::<f64>() / n as f64;
    let std = (adv.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / n as f64).sqrt().max(1e-8);
    let adv_n: Vec<f32> = adv.iter().map(|a| ((a - mean) / std) as f32).collect();
    let obs = matrix(&r.obs, r.obs_len, device);
    let xn_all = tch::no_grad(|| policy.norm.apply(&obs));
    let acts = matrix(&r.action.iter().flat_map(|a| [a[0] as f32, a[1] as f32]).collect::<Vec<_>>(), 2, device);
    let old_logp = Tensor::from_slice(&r.logp).to_device(device);
    let adv_t = Tensor::from_slice(&adv_n).to_device(device);
    let ret_t = Tensor::from_slice(&ret.iter().map(|&v| v as f32).collect::<Vec<_>>()).to_device(device);
    let mut stats = UpdateStats::default();
    let mut batches = 0.0;
    let mut order: Vec<usize> = (0..n).collect();
    for _ in 0..cfg.epochs {
        // Fisher–Yates with our seeded generator
        for i in (1..n).rev() {
            order.swap(i, rng.below(i + 1));
        }
        for chunk in order.chunks(cfg.minibatch.max(1)) {
            let ix = Tensor::from_slice(&chunk.iter().map(|&i| i as i64).collect::<Vec<_>>()).to_device(device);
            let xn = xn_all.index_select(0, &ix);
            let mean = policy.mean(&xn);
            let logp = policy.log_prob(&mean, &acts.index_select(0, &ix));
            let ratio = (&logp - old_logp.index_select(0, &ix)).exp();
            let a = adv_t.index_select(0, &ix);
            let surr1 = &ratio * &a;
            let surr2 = ratio.clamp(1.0 - cfg.clip, 1.0 + cfg.clip) * &a;
            let policy_loss = -surr1.min_other(&surr2).mean(Kind::Float);
            let value = critic.value(&xn);
            let value_loss = (value - ret_t.index_select(0, &ix)).square().mean(Kind::Float);
            let entropy = policy.entropy();
            let mut loss = &policy_loss + &value_loss * cfg.value_coef - &entropy * cfg.entropy_coef;
            if let (Some((ex, ea)), true) = (expert, cfg.bc_coef > 0.0) {
                let m = ex.size()[0] as usize;
                let pick: Vec<i64> = (0..chunk.len()).map(|_| rng.below(m) as i64).collect();
                let pick = Tensor::from_slice(&pick).to_device(device);
                let xe = tch::no_grad(|| policy.norm.apply(&ex.index_select(0, &pick)));
                let bc = (policy.mean(&xe) - ea.index_select(0, &pick)).square().mean(Kind::Float) * 2.0;
                stats.bc_mse += bc.double_value(&[]);
                loss += bc * cfg.bc_coef;
            }
            popt.zero_grad();
            copt.zero_grad();
            loss.backward();
            popt.clip_grad_norm(cfg.max_grad_norm);
            copt.clip_grad_norm(cfg.max_grad_norm);
            popt.step();
            copt.step();
            let clipped = (&ratio - 1.0).abs().gt(cfg.clip).to_kind(Kind::Float).mean(Kind::Float);
            stats.policy_loss += policy_loss.double_value(&[]);
            stats.value_loss += value_loss.double_value(&[]);
            stats.entropy += entropy.double_value(&[]);
            stats.clip_fraction += clipped.double_value(&[]);
            batches += 1.0;
        }
    }
    stats.policy_loss /= batches;
    stats.value_loss /= batches;
    stats.entropy /= batches;
    stats.clip_fraction /= batches;
    stats.bc_mse /= batches;
    stats
}

/// Deterministic actions (the Gaussians' means) for a batch of raw observations.
pub fn mean_actions(policy: &Policy, obs: &[f32], obs_len: usize) -> Vec<[f64; 2]> {
    let x = matrix(obs, obs_len, policy.vs.device());
    let xn = policy.norm.apply(&x);
    act(policy, &xn, &mut SplitMix64::new(0), true).0
}

/// The device a run uses: `cpu`, `cuda` (the first GPU) or `cuda:N`.
pub fn parse_device(s: &str) -> anyhow::Result<Device> {
    match s {
        "cpu" => Ok(Device::Cpu),
        "cuda" => {
            anyhow::ensure!(tch::Cuda::is_available(), "--device cuda: libtorch sees no CUDA device");
            Ok(Device::Cuda(0))
        }
        s if s.starts_with("cuda:") => {
            let n: usize = s[5..].parse().map_err(|_| anyhow::anyhow!("--device {s}: expected cuda:N"))?;
            anyhow::ensure!(n < tch::Cuda::device_count() as usize, "--device {s}: no such CUDA device");
            Ok(Device::Cuda(n))
        }
        _ => anyhow::bail!("--device {s}: expected cpu, cuda or cuda:N"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain of `n` samples with the given rewards and values, ending as `end`.
    fn chain(rewards: &[f32], values: &[f32], end: Outcome, boot: f32) -> Rollout {
        let n = rewards.len();
        Rollout {
            obs_len: 0,
            obs: vec![],
            action: vec![[0.0; 2]; n],
            logp: vec![0.0; n],
            value: values.to_vec(),
            reward: rewards.to_vec(),
            next: (0..n).map(|i| (i + 1 < n).then_some(i + 1)).collect(),
            boot_value: (0..n).map(|i| if i + 1 == n { boot } else { 0.0 }).collect(),
            outcome: (0..n).map(|i| if i + 1 == n { end } else { Outcome::Continue }).collect(),
        }
    }

    #[test]
    fn horizon_returns_are_the_analytic_n_step_returns() {
        // H = 4 steps of reward 1, cut at the horizon, critic value 2.5 there
        let (g, h, boot) = (0.9f64, 4, 2.5f32);
        let r = chain(&[1.0; 4], &[0.3, -0.2, 0.7, 0.1], Outcome::Truncated, boot);
        let (_, ret) = advantages(&r, g, 1.0);
        for (t, got) in ret.iter().enumerate() {
            let k = h - t;
            let want = (0..k).map(|i| g.powi(i as i32)).sum::<f64>() + g.powi(k as i32) * boot as f64;
            assert!((got - want).abs() < 1e-6, "t {t}: {got} vs {want}");
        }
        // the same chain ending for good: no bootstrap
        let r = chain(&[1.0; 4], &[0.3, -0.2, 0.7, 0.1], Outcome::Terminal, boot);
        let (_, ret) = advantages(&r, g, 1.0);
        assert!((ret[0] - (1.0 + g + g * g + g * g * g)).abs() < 1e-6);
        assert!((ret[3] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn gae_matches_its_definition() {
        let (g, l) = (0.95f64, 0.8f64);
        let rew = [0.5f32, -1.0, 2.0];
        let val = [1.0f32, 0.5, -0.5];
        let boot = 3.0f32;
        let r = chain(&rew, &val, Outcome::Truncated, boot);
        let (adv, _) = advantages(&r, g, l);
        let next_v = [val[1] as f64, val[2] as f64, boot as f64];
        let delta: Vec<f64> = (0..3).map(|t| rew[t] as f64 + g * next_v[t] - val[t] as f64).collect();
        let want0 = delta[0] + g * l * delta[1] + (g * l).powi(2) * delta[2];
        assert!((adv[0] - want0).abs() < 1e-6, "{} vs {want0}", adv[0]);
        assert!((adv[2] - delta[2]).abs() < 1e-6);
    }
}
