//! The learning core on problems with known answers: PPO finds the optimum of a small control
//! problem, and behaviour cloning reaches near-zero error on a linear expert.

use tch::{Device, Kind, Tensor};
use vibe_shared::rng::SplitMix64;
use vibe_trainer::learn::adam::Adam;
use vibe_trainer::learn::net::{matrix, seeded, Critic, NetConfig, Policy, Shape};
use vibe_trainer::learn::ppo::{advantages, collect, mean_actions, update, Outcome, PpoConfig, VecEnv};

/// Observations: a dummy "LiDAR" block (zeros) and the point's position in the tail.
const SHAPE: Shape = Shape { lidar_len: 4, lidar_channels: 1, beams: 4, tail_len: 2 };

/// A point in the plane that should go to the origin: action = displacement (clamped to 0.5 m),
/// reward −|p'|², episodes of 8 steps cut (truncated) at the end. The optimum moves straight to
/// the origin: a = −p while |p| ≤ 0.5.
struct Reach {
    p: Vec<[f64; 2]>,
    t: Vec<usize>,
    rng: SplitMix64,
}

impl Reach {
    fn new(rows: usize, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed);
        let p = (0..rows).map(|_| [rng.range(-0.5, 0.5), rng.range(-0.5, 0.5)]).collect();
        Self { p, t: vec![0; rows], rng }
    }
    fn write(&self, i: usize, out: &mut [f32]) {
        out[..4].iter_mut().for_each(|v| *v = 0.0);
        out[4] = self.p[i][0] as f32;
        out[5] = self.p[i][1] as f32;
    }
}

impl VecEnv for Reach {
    fn rows(&self) -> usize {
        self.p.len()
    }
    fn obs_len(&self) -> usize {
        6
    }
    fn observe(&mut self, obs: &mut [f32], active: &mut [bool]) {
        for i in 0..self.p.len() {
            self.write(i, &mut obs[i * 6..(i + 1) * 6]);
            active[i] = true;
        }
    }
    fn step(
        &mut self,
        a: &[[f64; 2]],
        out: &mut [Outcome],
        reward: &mut [f32],
        boot: &mut [f32],
    ) -> anyhow::Result<()> {
        for i in 0..self.p.len() {
            for (p, a) in self.p[i].iter_mut().zip(a[i]) {
                *p += a.clamp(-0.5, 0.5);
            }
            reward[i] = -(self.p[i][0].powi(2) + self.p[i][1].powi(2)) as f32;
            self.t[i] += 1;
            if self.t[i] == 8 {
                out[i] = Outcome::Truncated;
                self.write(i, &mut boot[i * 6..(i + 1) * 6]);
                self.p[i] = [self.rng.range(-0.5, 0.5), self.rng.range(-0.5, 0.5)];
                self.t[i] = 0;
            } else {
                out[i] = Outcome::Continue;
            }
        }
        Ok(())
    }
}

fn ppo_run(seed: u64) {
    tch::set_num_threads(1);
    let net = NetConfig { hidden: 32, ..NetConfig::default() };
    let lr = 1e-3;
    let (mut policy, critic) =
        seeded(seed, || (Policy::new(SHAPE, &net, Device::Cpu), Critic::new(SHAPE, &net, Device::Cpu)));
    let cfg = PpoConfig { lr, gamma: 0.9, minibatch: 128, epochs: 8, ..PpoConfig::default() };
    let (mut popt, mut copt) = (Adam::new(&policy.vs, cfg.lr), Adam::new(&critic.vs, cfg.lr));
    let mut env = Reach::new(16, 3);
    let mut rng = SplitMix64::new(9);
    let mean_reward =
        |r: &vibe_trainer::learn::ppo::Rollout| r.reward.iter().map(|&x| x as f64).sum::<f64>() / r.len() as f64;
    let first = collect(&mut env, &mut policy, &critic, 512, true, &mut rng).unwrap();
    let start = mean_reward(&first);
    for _ in 0..60 {
        let r = collect(&mut env, &mut policy, &critic, 512, true, &mut rng).unwrap();
        let (adv, ret) = advantages(&r, cfg.gamma, cfg.gae_lambda);
        update(&policy, &critic, &mut popt, &mut copt, &r, &adv, &ret, &cfg, None, &mut rng);
    }
    // the learnt mean action against the optimum −p on fresh points
    let mut probe = SplitMix64::new(77);
    let pts: Vec<[f64; 2]> = (0..200).map(|_| [probe.range(-0.4, 0.4), probe.range(-0.4, 0.4)]).collect();
    let obs: Vec<f32> = pts.iter().flat_map(|p| [0.0, 0.0, 0.0, 0.0, p[0] as f32, p[1] as f32]).collect();
    let acts = mean_actions(&policy, &obs, 6);
    let err = pts.iter().zip(&acts).map(|(p, a)| ((a[0] + p[0]).powi(2) + (a[1] + p[1]).powi(2)).sqrt()).sum::<f64>()
        / pts.len() as f64;
    let spread = pts.iter().map(|p| p[0].hypot(p[1])).sum::<f64>() / pts.len() as f64;
    let end = mean_reward(&collect(&mut env, &mut policy, &critic, 512, true, &mut rng).unwrap());
    println!("seed {seed}: mean reward {start:.4} -> {end:.4}; mean |a + p| {err:.4} m (|p| {spread:.3} m)");
    assert!(err < 0.25 * spread, "the policy is {err:.3} m from the optimal action on average");
    assert!(end > 0.3 * start, "the reward should approach 0: {start} -> {end}");
}

#[test]
fn ppo_learns_the_optimal_controller() {
    // two seeds: the result must not hinge on one lucky initialisation
    for seed in [1, 2] {
        ppo_run(seed);
    }
}

#[test]
fn behaviour_cloning_fits_a_linear_expert() {
    tch::set_num_threads(1);
    let mut policy = seeded(2, || Policy::new(SHAPE, &NetConfig::default(), Device::Cpu));
    let mut rng = SplitMix64::new(4);
    let n = 2048;
    let obs: Vec<f32> =
        (0..n).flat_map(|_| [0.0, 0.0, 0.0, 0.0, rng.range(-1.0, 1.0) as f32, rng.range(-1.0, 1.0) as f32]).collect();
    // the expert: a = W p with W = [[0.3, -0.1], [0.05, 0.2]]
    let act: Vec<f32> = obs.chunks(6).flat_map(|o| [0.3 * o[4] - 0.1 * o[5], 0.05 * o[4] + 0.2 * o[5]]).collect();
    let x = matrix(&obs, 6, Device::Cpu);
    let y = matrix(&act, 2, Device::Cpu);
    policy.norm.update(&x);
    let mut opt = Adam::new(&policy.vs, 3e-3);
    for _ in 0..800 {
        let ix = Tensor::from_slice(&(0..128).map(|_| rng.below(n) as i64).collect::<Vec<_>>());
        let xn = policy.norm.apply(&x.index_select(0, &ix));
        let loss = (policy.mean(&xn) - y.index_select(0, &ix)).square().mean(Kind::Float);
        opt.zero_grad();
        loss.backward();
        opt.step();
    }
    let mse = (policy.mean(&policy.norm.apply(&x)) - &y).square().mean(Kind::Float).double_value(&[]);
    let var = y.var(false).double_value(&[]);
    println!("BC mse {mse:.2e} m² against action variance {var:.2e}");
    assert!(mse < 1e-3 * var.max(1e-9) * 10.0, "BC error {mse} is not near zero (variance {var})");
}
