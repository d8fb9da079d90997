//! The training configuration: one TOML file, one documented section per algorithm, unknown keys
//! rejected. `vibe-train train --example-config` prints [`EXAMPLE`], which parses to the defaults.

use super::net::NetConfig;
use super::ppo::PpoConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;
use vibe_shared::formats::config::{parse_toml, Validate};

/// The learning algorithms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// Behaviour cloning: regression of expert displacements, no simulator.
    Bc,
    /// GAIL: episodes from an expert trajectory's start to its end.
    Gail,
    /// PS-GAIL: one shared policy, a curriculum over the number of controlled agents.
    PsGail,
    /// Horizon GAIL: episodes of H steps from random expert states, H growing.
    HorizonGail,
}

impl Algorithm {
    /// Every algorithm, in the paper's order.
    pub const ALL: [Algorithm; 4] = [Self::Bc, Self::Gail, Self::PsGail, Self::HorizonGail];

    /// The name used in files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Bc => "bc",
            Self::Gail => "gail",
            Self::PsGail => "ps-gail",
            Self::HorizonGail => "horizon-gail",
        }
    }
}

/// Settings common to every run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Epochs (the paper: 5000).
    pub epochs: usize,
    /// Environment interactions per epoch (the paper: 1024); for BC, expert samples per epoch.
    pub interactions_per_epoch: usize,
    /// Parallel environments (rows of the rollout).
    pub envs: usize,
    /// Save a checkpoint every this many epochs (and at the end).
    pub checkpoint_every: usize,
    /// Threads libtorch may use (1 is fastest for these small networks and keeps runs exact).
    pub torch_threads: i32,
    /// At most this many expert (observation, action) pairs are kept (every k-th step).
    pub max_expert_pairs: usize,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            epochs: 5000,
            interactions_per_epoch: 1024,
            envs: 16,
            checkpoint_every: 100,
            torch_threads: 1,
            max_expert_pairs: 50_000,
        }
    }
}

/// The simulator's observation settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSection {
    /// LiDAR beams over 2π.
    pub beams: usize,
    /// LiDAR range, metres.
    pub range_m: f64,
    /// Scans stacked.
    pub stack: usize,
    /// A track ending within this distance of an exit has that exit as its goal, metres.
    pub exit_match_m: f64,
    /// The goal is reached within this distance of the goal region, metres.
    pub goal_radius_m: f64,
    /// A vehicle's centre is off-road only this far beyond the drivable surface, metres.
    pub offroad_tolerance_m: f64,
    /// Observations carry the waypoints of the route to the goal (routes learnt from the
    /// training split; layout version 2). `false`: layout version 1, goal distance and bearing only.
    pub route: bool,
    /// How controlled agents move by their actions: `arc` (a kinematic bicycle's arc, curvature
    /// limited per class) or `chord` (layout version 1: straight to the displaced point).
    pub motion: crate::sim::obs::Motion,
    /// Observations end with the agent's pace, the mean speed of its recorded trip from the
    /// frame it took control (layout version 3).
    pub pace: bool,
    /// Observations end with what stands on the route ahead: the gap to the first road user on
    /// it, its relative speed, whether it is vulnerable, and the gap to where another road user
    /// will be within 2 s (layout version 4).
    pub path: bool,
    /// With `path`: the gaps to where others will be leave out the vehicles this agent gets
    /// ahead of by half a second, so two cars converging on a point agree who goes first
    /// (layout version 5; false: version 4).
    pub path_priority: bool,
    /// With `path`: the policy's forward step is limited so that braking at 4 m/s² stops it 1 m
    /// behind the road user on its route now and before a point of it taken within 2 s
    /// (`sim::shield`; in the exported graph too).
    pub shield: bool,
}

impl Default for SimSection {
    fn default() -> Self {
        let d = crate::sim::world::SimConfig::default();
        Self {
            beams: d.lidar.beams,
            range_m: d.lidar.range,
            stack: d.stack,
            exit_match_m: d.exit_match_m,
            goal_radius_m: d.goal_radius_m,
            offroad_tolerance_m: crate::sim::world::DEFAULT_OFFROAD_TOLERANCE_M,
            route: d.route,
            motion: d.motion,
            pace: d.pace,
            path: d.path,
            path_priority: d.path_priority,
            shield: d.shield,
        }
    }
}

impl SimSection {
    /// The simulator settings for training (collisions end episodes).
    pub fn sim_config(&self) -> crate::sim::world::SimConfig {
        crate::sim::world::SimConfig {
            lidar: crate::sim::lidar::LidarConfig { beams: self.beams, range: self.range_m },
            stack: self.stack,
            exit_match_m: self.exit_match_m,
            goal_radius_m: self.goal_radius_m,
            end_on_collision: true,
            release_at_goal: true,
            route: self.route,
            motion: self.motion,
            pace: self.pace,
            path: self.path,
            path_priority: self.path_priority,
            shield: self.shield,
        }
    }

    /// The goal and off-road rules, as an exported policy's sidecar carries them.
    pub fn rules(&self) -> crate::sim::obs::SimRules {
        crate::sim::obs::SimRules {
            exit_match_m: self.exit_match_m,
            goal_radius_m: self.goal_radius_m,
            offroad_tolerance_m: self.offroad_tolerance_m,
        }
    }

    /// Index `scene` with this section's LiDAR and off-road settings.
    pub fn scene_index(&self, scene: vibe_shared::formats::scene::Scene) -> Option<crate::sim::world::SceneIndex> {
        let lidar = crate::sim::lidar::LidarConfig { beams: self.beams, range: self.range_m };
        Some(crate::sim::world::SceneIndex::new(scene, lidar)?.with_offroad_tolerance(self.offroad_tolerance_m))
    }
}

/// Behaviour cloning.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcConfig {
    /// Adam learning rate.
    pub lr: f64,
    /// Samples per minibatch.
    pub minibatch: usize,
    /// DART-style noise injection: the expert replay's executed displacement gets Gaussian noise
    /// of this many metres per step and each label corrects the drift (0: the expert's own
    /// steps). Used by BC and by the GAIL variants' BC pretraining and BC term; their
    /// discriminators always see the expert's own pairs.
    pub noise_m: f64,
    /// A label corrects the offset from the recording over this many steps.
    pub correct_steps: f64,
    /// Ego-motion dropout (ChauffeurNet's past-motion dropout against the inertia of cloned
    /// policies): this fraction of every BC minibatch's samples has its own-motion cues erased —
    /// the speed scalar set to 0 and the older scans' road-edge and crosswalk channels replaced by
    /// the newest scan's — so that "stood still a moment ago" stops predicting "stands still"
    /// (0: none).
    pub ego_dropout: f64,
}

impl Default for BcConfig {
    fn default() -> Self {
        Self { lr: 1e-3, minibatch: 256, noise_m: 0.05, correct_steps: 5.0, ego_dropout: 0.0 }
    }
}

/// The discriminator shared by the three GAIL variants' sections.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DiscConfig {
    /// Adam learning rate of the discriminator.
    pub lr: f64,
    /// Discriminator minibatch steps per epoch.
    pub steps: usize,
    /// Pairs per discriminator minibatch (as many expert pairs as policy pairs).
    pub minibatch: usize,
    /// Rewards −log D are clipped to at most this.
    pub reward_clip: f64,
}

impl Default for DiscConfig {
    fn default() -> Self {
        Self { lr: 3e-4, steps: 4, minibatch: 256, reward_clip: 10.0 }
    }
}

/// GAIL.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct GailConfig {
    /// The discriminator.
    pub disc: DiscConfig,
}

/// PS-GAIL's curriculum over the number of controlled agents.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PsGailConfig {
    /// The discriminator.
    pub disc: DiscConfig,
    /// Controlled vehicles at the start.
    pub agents_start: usize,
    /// One more controlled vehicle every this many epochs.
    pub agents_every: usize,
    /// Most controlled vehicles.
    pub agents_max: usize,
    /// Steps before an episode is cut (its returns bootstrap).
    pub max_steps: usize,
}

impl Default for PsGailConfig {
    fn default() -> Self {
        Self { disc: DiscConfig::default(), agents_start: 1, agents_every: 500, agents_max: 8, max_steps: 300 }
    }
}

/// Horizon GAIL's growing horizon.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HorizonGailConfig {
    /// The discriminator.
    pub disc: DiscConfig,
    /// Horizon at the start, steps.
    pub horizon_start: usize,
    /// One more step every this many epochs (the paper: 100).
    pub horizon_every: usize,
    /// Largest horizon (0: no limit).
    pub horizon_max: usize,
    /// GAE λ for this algorithm (1: the n-step return with n = H, as in the paper).
    pub gae_lambda: f64,
}

impl Default for HorizonGailConfig {
    fn default() -> Self {
        Self { disc: DiscConfig::default(), horizon_start: 1, horizon_every: 100, horizon_max: 0, gae_lambda: 1.0 }
    }
}

/// The whole training configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Run settings.
    pub run: RunConfig,
    /// Observation settings.
    pub sim: SimSection,
    /// Network sizes.
    pub net: NetConfig,
    /// The PPO core (GAIL variants).
    pub ppo: PpoConfig,
    /// Behaviour cloning.
    pub bc: BcConfig,
    /// GAIL.
    pub gail: GailConfig,
    /// PS-GAIL.
    pub ps_gail: PsGailConfig,
    /// Horizon GAIL.
    pub horizon_gail: HorizonGailConfig,
}

impl Validate for TrainConfig {
    fn validate(&self, source: &Path) -> vibe_shared::error::Result<()> {
        use vibe_shared::formats::config::check_positive;
        let err = |key: &str, what: &str| Err(vibe_shared::error::FormatError::key(source, key, what.to_string()));
        if self.run.interactions_per_epoch == 0 {
            return err("run.interactions_per_epoch", "must be at least 1");
        }
        if self.run.envs == 0 {
            return err("run.envs", "must be at least 1");
        }
        if self.sim.beams == 0 || self.sim.stack == 0 {
            return err("sim.beams", "beams and stack must be at least 1");
        }
        check_positive(source, "sim.range_m", self.sim.range_m)?;
        check_positive(source, "net.init_std", self.net.init_std)?;
        if self.net.conv1 < 1 || self.net.conv2 < 1 || self.net.hidden < 1 {
            return err("net.hidden", "conv1, conv2 and hidden must be at least 1");
        }
        if self.ppo.epochs == 0 || self.ppo.minibatch == 0 {
            return err("ppo.minibatch", "epochs and minibatch must be at least 1");
        }
        for (key, d) in [
            ("gail.disc.lr", &self.gail.disc),
            ("ps_gail.disc.lr", &self.ps_gail.disc),
            ("horizon_gail.disc.lr", &self.horizon_gail.disc),
        ] {
            check_positive(source, key, d.lr)?;
            check_positive(source, key, d.reward_clip)?;
        }
        if !(0.0..=1.0).contains(&self.horizon_gail.gae_lambda) {
            return err("horizon_gail.gae_lambda", "must be in [0, 1]");
        }
        check_positive(source, "ppo.lr", self.ppo.lr)?;
        check_positive(source, "bc.lr", self.bc.lr)?;
        if !(self.bc.noise_m.is_finite() && self.bc.noise_m >= 0.0) {
            return err("bc.noise_m", "must be a distance (0 or more)");
        }
        if !(self.bc.correct_steps.is_finite() && self.bc.correct_steps >= 1.0) {
            return err("bc.correct_steps", "must be at least 1");
        }
        if !(0.0..=1.0).contains(&self.bc.ego_dropout) {
            return err("bc.ego_dropout", "must be a fraction in [0, 1]");
        }
        for (key, v) in
            [("ppo.collision_penalty", self.ppo.collision_penalty), ("ppo.offroad_penalty", self.ppo.offroad_penalty)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return err(key, "must be a cost (0 or more)");
            }
        }
        if !(0.0..=1.0).contains(&self.ppo.gamma) || !(0.0..=1.0).contains(&self.ppo.gae_lambda) {
            return err("ppo.gamma", "gamma and gae_lambda must be in [0, 1]");
        }
        if self.horizon_gail.horizon_start == 0 || self.horizon_gail.horizon_every == 0 {
            return err("horizon_gail.horizon_start", "horizon_start and horizon_every must be at least 1");
        }
        if self.ps_gail.agents_start == 0 || self.ps_gail.agents_every == 0 || self.ps_gail.agents_max == 0 {
            return err("ps_gail.agents_start", "agents_start, agents_every and agents_max must be at least 1");
        }
        Ok(())
    }
}

impl TrainConfig {
    /// Read and check a configuration file.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Self::parse(&text, path)
    }

    /// Parse and check configuration text.
    pub fn parse(text: &str, source: &Path) -> anyhow::Result<Self> {
        let cfg: Self = parse_toml(text, source)?;
        cfg.validate(source)?;
        Ok(cfg)
    }
}

/// A commented configuration with every default.
pub const EXAMPLE: &str = r#"# vibe-train train configuration. Every key is optional; these are the defaults.

[run]
epochs = 5000                 # the paper's budget: 5000 epochs ...
interactions_per_epoch = 1024 # ... of 1024 environment interactions (BC: expert samples)
envs = 16                     # parallel environments (PS-GAIL: each with agents_max slots)
checkpoint_every = 100        # checkpoint (and restart episodes) every N epochs
torch_threads = 1             # libtorch threads; 1 is fastest for these networks and exact
max_expert_pairs = 50000      # expert (observation, action) pairs kept, every k-th step

[sim]
beams = 64                    # pseudo-LiDAR beams over 2*pi
range_m = 30.0                # LiDAR range, metres
stack = 4                     # scans stacked in an observation
exit_match_m = 8.0            # a track ending this near an exit has that exit as its goal
goal_radius_m = 3.0           # goal reached within this distance of the goal region
offroad_tolerance_m = 1.0     # a vehicle is off-road only this far beyond the drivable surface
route = true                  # observations carry waypoints of the route to the goal (learnt from the data)
motion = "chord"              # "chord": to the displaced point, heading along it; "arc": a curvature-limited arc
pace = true                   # observations end with the agent's pace (its recorded trip's mean speed)
path = true                   # observations end with what stands on the route ahead (gap, relative speed)
path_priority = true          # with path: leave out of the gaps the vehicles this car reaches a point before
shield = true                 # with path: never drive faster than braking at 4 m/s^2 allows before the road user on the route or a point taken within 2 s

[net]
conv1 = 15                    # channels of the first 1x1 convolution (paper: 15)
conv2 = 3                     # channels of the second (paper: 3)
hidden = 64                   # width of the fully connected layers
init_std = 0.1                # initial policy standard deviation, metres per step

[ppo]                         # the one PPO core of the three GAIL variants
gamma = 0.99
gae_lambda = 0.95             # GAIL and PS-GAIL; Horizon GAIL has its own below
clip = 0.2
value_coef = 0.5
entropy_coef = 0.0
lr = 0.0003
max_grad_norm = 0.5
epochs = 4                    # passes over each rollout
minibatch = 256
bc_pretrain_epochs = 1000     # epochs of BC before the first adversarial epoch (0: none)
bc_coef = 20.0                # weight of a BC loss on expert pairs added to the PPO loss (0: none)
goal_terminal = false         # true: reaching the goal ends the return (survival bias under GAIL; ablation only)
collision_penalty = 0.0       # reward augmentation (RAIL): cost of a step that collides with another agent
offroad_penalty = 0.0         # the same for a step that leaves the road

[bc]
lr = 0.001
minibatch = 256
noise_m = 0.05                # DART: noise on the expert replay's steps, m (labels correct the drift; 0: none)
correct_steps = 5.0           # a label corrects the offset from the recording over this many steps
ego_dropout = 0.0             # fraction of BC samples with their own-motion cues erased (speed, older road scans)

[gail.disc]
lr = 0.0003                   # discriminator Adam learning rate
steps = 4                     # discriminator minibatches per epoch
minibatch = 256               # policy pairs (and as many expert pairs) per minibatch
reward_clip = 10.0            # reward -log D clipped to at most this

[ps_gail]
agents_start = 1              # controlled vehicles at the start ...
agents_every = 500            # ... one more every N epochs ...
agents_max = 8                # ... up to this many
max_steps = 300               # episode cut after this many steps (returns bootstrap)

[ps_gail.disc]
lr = 0.0003
steps = 4
minibatch = 256
reward_clip = 10.0

[horizon_gail]
horizon_start = 1             # H at the start ...
horizon_every = 100           # ... one more step every N epochs (the paper: 100) ...
horizon_max = 0               # ... up to this (0: no limit)
gae_lambda = 1.0              # 1: the n-step return with n = H, bootstrapped at the horizon

[horizon_gail.disc]
lr = 0.0003
steps = 4
minibatch = 256
reward_clip = 10.0
"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn example_parses_to_the_defaults() {
        let cfg = TrainConfig::parse(EXAMPLE, Path::new("example.toml")).unwrap();
        assert_eq!(cfg, TrainConfig::default());
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_text_never_panics(text in ".{0,400}") {
            let _ = TrainConfig::parse(&text, Path::new("fuzz.toml"));
        }

        #[test]
        fn arbitrary_values_in_known_keys_never_panic(
            key in proptest::sample::select(vec!["run.epochs", "ppo.gamma", "sim.range_m", "horizon_gail.horizon_every", "net.hidden", "bc.lr"]),
            value in proptest::sample::select(vec!["0", "-1", "nan", "inf", "1e308", "\"x\"", "[]", "18446744073709551616"]),
        ) {
            let (table, field) = key.split_once('.').unwrap();
            let _ = TrainConfig::parse(&format!("[{table}]\n{field} = {value}\n"), Path::new("fuzz.toml"));
        }
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_key() {
        let e = TrainConfig::parse("[ppo]\nlearning_rate = 1.0\n", Path::new("t.toml")).unwrap_err();
        assert!(e.to_string().contains("learning_rate"), "{e}");
        let e = TrainConfig::parse("[horizon_gail]\nhorizon_every = 0\n", Path::new("t.toml")).unwrap_err();
        assert!(e.to_string().contains("horizon_gail.horizon_start"), "{e}");
    }
}
