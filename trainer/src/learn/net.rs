//! The networks of the paper, in tch: policy, critic and discriminator on one core.
//!
//! Core: the LiDAR stack (`stack × channels` input channels over `beams` positions) → 1×1
//! convolution to 15 channels → 1×1 convolution to 3 channels (channel mixing that keeps the
//! beams' layout) → a fully connected layer; its output is concatenated with the scalar features
//! and the goal-exit one-hot (and, for the discriminator, the action) → a second fully connected
//! layer. Activations are tanh.
//!
//! - [`Policy`]: core → mean of a Gaussian over the `(forward, left)` displacement, with a learnt
//!   state-independent log standard deviation. It owns the observation normaliser (running mean
//!   and variance, stored with its weights and frozen at export), so an exported policy needs
//!   nothing else.
//! - [`Critic`]: core → state value.
//! - [`Discriminator`]: core with the action → logit of "this pair came from the policy".
//!
//! Critic and discriminator read observations normalised by the policy's normaliser.

use crate::sim::obs::ObsLayout;
use tch::nn;
use tch::{Device, Kind, Tensor};

/// Sizes of the networks.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// Channels of the first 1×1 convolution (15 in the paper).
    pub conv1: i64,
    /// Channels of the second 1×1 convolution (3 in the paper).
    pub conv2: i64,
    /// Width of the fully connected layers.
    pub hidden: i64,
    /// Initial standard deviation of the policy's displacement, metres.
    pub init_std: f64,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self { conv1: 15, conv2: 3, hidden: 64, init_std: 0.1 }
    }
}

/// Where the parts of an observation are, as the networks need it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    /// Values of the LiDAR stack.
    pub lidar_len: i64,
    /// Its input channels (`stack × channels`).
    pub lidar_channels: i64,
    /// Its beams.
    pub beams: i64,
    /// Values after the stack.
    pub tail_len: i64,
}

impl Shape {
    /// The shape of a simulator observation layout.
    pub fn of(layout: &ObsLayout) -> Self {
        Self {
            lidar_len: layout.lidar_len() as i64,
            lidar_channels: layout.lidar_channels() as i64,
            beams: layout.lidar.beams as i64,
            tail_len: layout.tail_len() as i64,
        }
    }

    /// Values per observation.
    pub fn len(&self) -> i64 {
        self.lidar_len + self.tail_len
    }

    /// Whether observations are empty (never for a real layout).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Running mean and variance of observations (Chan et al.'s parallel update), kept in the
/// policy's variable store so that checkpoints and exports carry it.
#[derive(Debug)]
pub struct Normaliser {
    /// Mean per value.
    pub mean: Tensor,
    /// Variance per value.
    pub var: Tensor,
    /// Observations seen (a 1-element tensor, f64).
    pub count: Tensor,
}

impl Normaliser {
    fn new(p: &nn::Path, len: i64) -> Self {
        let mean = p.zeros_no_train("mean", &[len]);
        let var = p.ones_no_train("var", &[len]);
        let count = p.zeros_no_train("count", &[1]);
        Self { mean, var, count }
    }

    /// Merge a batch `[n, len]` into the statistics.
    pub fn update(&mut self, x: &Tensor) {
        tch::no_grad(|| {
            let n = x.size()[0] as f64;
            if n == 0.0 {
                return;
            }
            let bm = x.mean_dim(0, false, Kind::Float);
            let bv = x.var_dim(0, false, false);
            let c = self.count.double_value(&[0]);
            let total = c + n;
            let delta = &bm - &self.mean;
            let new_mean = &self.mean + &delta * (n / total);
            let m2 = &self.var * c + bv * n + delta.square() * (c * n / total);
            self.mean.copy_(&new_mean);
            self.var.copy_(&(m2 / total));
            let _ = self.count.fill_(total);
        });
    }

    /// `(x − mean) / sqrt(var + 1e-8)`, clamped to ±10; values never seen to vary pass as
    /// `x − mean`.
    pub fn apply(&self, x: &Tensor) -> Tensor {
        ((x - &self.mean) / (&self.var + 1e-8).sqrt()).clamp(-10.0, 10.0)
    }
}

/// The shared core.
#[derive(Debug)]
pub struct Core {
    shape: Shape,
    conv1: nn::Conv1D,
    conv2: nn::Conv1D,
    fc1: nn::Linear,
    fc2: nn::Linear,
}

impl Core {
    /// A core under `p` for observations of `shape`, with `extra` inputs beside the tail
    /// (the discriminator's action).
    pub fn new(p: &nn::Path, shape: Shape, extra: i64, cfg: &NetConfig) -> Self {
        let conv1 = nn::conv1d(p / "conv1", shape.lidar_channels, cfg.conv1, 1, Default::default());
        let conv2 = nn::conv1d(p / "conv2", cfg.conv1, cfg.conv2, 1, Default::default());
        let fc1 = nn::linear(p / "fc1", cfg.conv2 * shape.beams, cfg.hidden, Default::default());
        let fc2 = nn::linear(p / "fc2", cfg.hidden + shape.tail_len + extra, cfg.hidden, Default::default());
        Self { shape, conv1, conv2, fc1, fc2 }
    }

    /// Features `[n, hidden]` of normalised observations `[n, len]` (and `extra` `[n, k]`).
    pub fn forward(&self, x: &Tensor, extra: Option<&Tensor>) -> Tensor {
        let s = self.shape;
        let lidar = x.narrow(1, 0, s.lidar_len).view([-1, s.lidar_channels, s.beams]);
        let h = lidar.apply(&self.conv1).tanh().apply(&self.conv2).tanh().flatten(1, -1);
        let h = h.apply(&self.fc1).tanh();
        let tail = x.narrow(1, s.lidar_len, s.tail_len);
        let cat = match extra {
            Some(e) => Tensor::cat(&[h, tail, e.shallow_clone()], 1),
            None => Tensor::cat(&[h, tail], 1),
        };
        cat.apply(&self.fc2).tanh()
    }
}

/// The policy: a Gaussian over the displacement.
#[derive(Debug)]
pub struct Policy {
    /// Its variables (weights and the normaliser).
    pub vs: nn::VarStore,
    /// The observation normaliser.
    pub norm: Normaliser,
    core: Core,
    head: nn::Linear,
    /// Log standard deviation per action value.
    pub log_std: Tensor,
}

impl Policy {
    /// A freshly initialised policy (tch's generator: seed it first).
    pub fn new(shape: Shape, cfg: &NetConfig, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let p = vs.root();
        let norm = Normaliser::new(&(&p / "norm"), shape.len());
        let core = Core::new(&(&p / "core"), shape, 0, cfg);
        let head = nn::linear(&p / "head", cfg.hidden, 2, Default::default());
        // start near "no displacement" (the usual small policy-head initialisation): early
        // actions are then the exploration noise, not an arbitrary drift
        tch::no_grad(|| {
            let mut w = head.ws.shallow_clone();
            let small = &w * 0.01;
            w.copy_(&small);
            if let Some(b) = &head.bs {
                let mut b = b.shallow_clone();
                let _ = b.zero_();
            }
        });
        let log_std = p.var("log_std", &[2], nn::Init::Const(cfg.init_std.ln()));
        Self { vs, norm, core, head, log_std }
    }

    /// The mean displacement for normalised observations.
    pub fn mean(&self, xn: &Tensor) -> Tensor {
        self.core.forward(xn, None).apply(&self.head)
    }

    /// Log-density of `actions` `[n, 2]` under the Gaussians at `mean`, `[n]`.
    pub fn log_prob(&self, mean: &Tensor, actions: &Tensor) -> Tensor {
        let z = (actions - mean) / self.log_std.exp();
        (z.square() * -0.5 - &self.log_std - 0.5 * (2.0 * std::f64::consts::PI).ln()).sum_dim_intlist(
            1,
            false,
            Kind::Float,
        )
    }

    /// Entropy of the Gaussian (the same for every state).
    pub fn entropy(&self) -> Tensor {
        (&self.log_std + 0.5 + 0.5 * (2.0 * std::f64::consts::PI).ln()).sum(Kind::Float)
    }
}

/// The critic: a state value.
#[derive(Debug)]
pub struct Critic {
    /// Its variables.
    pub vs: nn::VarStore,
    core: Core,
    head: nn::Linear,
}

impl Critic {
    /// A freshly initialised critic.
    pub fn new(shape: Shape, cfg: &NetConfig, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let p = vs.root();
        let core = Core::new(&(&p / "core"), shape, 0, cfg);
        let head = nn::linear(&p / "head", cfg.hidden, 1, Default::default());
        Self { vs, core, head }
    }

    /// Values `[n]` of normalised observations.
    pub fn value(&self, xn: &Tensor) -> Tensor {
        self.core.forward(xn, None).apply(&self.head).squeeze_dim(1)
    }
}

/// The discriminator: the logit that an (observation, action) pair came from the policy.
#[derive(Debug)]
pub struct Discriminator {
    /// Its variables.
    pub vs: nn::VarStore,
    core: Core,
    head: nn::Linear,
}

impl Discriminator {
    /// A freshly initialised discriminator.
    pub fn new(shape: Shape, cfg: &NetConfig, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let p = vs.root();
        let core = Core::new(&(&p / "core"), shape, 2, cfg);
        let head = nn::linear(&p / "head", cfg.hidden, 1, Default::default());
        Self { vs, core, head }
    }

    /// Logits `[n]` for normalised observations and actions (metres; scaled ×10 inside so
    /// displacements of a few decimetres are of order one).
    pub fn logit(&self, xn: &Tensor, actions: &Tensor) -> Tensor {
        self.core.forward(xn, Some(&(actions * 10.0))).apply(&self.head).squeeze_dim(1)
    }
}

/// A `[rows, cols]` f32 tensor of a flat slice.
pub fn matrix(data: &[f32], cols: usize, device: Device) -> Tensor {
    Tensor::from_slice(data).view([(data.len() / cols.max(1)) as i64, cols as i64]).to_device(device)
}

/// The values of a tensor as f32.
pub fn values(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(&t.to_device(Device::Cpu).to_kind(Kind::Float).flatten(0, -1)).unwrap_or_default()
}

/// Run `f` (network construction) with libtorch's global generator seeded, under a process-wide
/// lock: two runs in one process (tests, a scheduler) then never draw each other's weights.
pub fn seeded<T>(seed: u64, f: impl FnOnce() -> T) -> T {
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = INIT.lock().unwrap_or_else(|e| e.into_inner());
    tch::manual_seed(seed as i64);
    f()
}

/// Save a variable store's tensors sorted by name: the same weights give the same bytes (tch's
/// `VarStore::save` writes them in hash-map order, which differs from process to process), so
/// runs can be compared file to file. `VarStore::load` reads either.
pub fn save_vars(vs: &nn::VarStore, path: impl AsRef<std::path::Path>) -> Result<(), tch::TchError> {
    let mut named: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    Tensor::save_multi(&named, path)
}
