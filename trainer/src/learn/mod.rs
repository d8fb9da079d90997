//! Learning from demonstration: BC, GAIL, PS-GAIL and Horizon GAIL on one PPO core (tch).
//!
//! - [`net`]: the paper's policy, critic and discriminator (LiDAR stack → 1×1 convolutions → fully
//!   connected layers with heading, goal distance and goal exit), the observation normaliser.
//! - [`adam`]: Adam with checkpointable state.
//! - [`average`]: the mean of a run's policy snapshots (weight averaging).
//! - [`ppo`]: the PPO core — rollouts, truncation-aware returns, GAE(λ), clipped updates.
//! - [`env`](mod@env): the simulator as the learners' environment; the expert's (observation, action) pairs.
//! - [`export`]: the policy as ONNX (normaliser inside) with its JSON sidecar.
//! - [`config`]: the training TOML, one section per algorithm.
//! - [`train`]: a run of one algorithm with checkpoints, resume and metrics.
//! - the commands: [`crate::cli::train`] (`train`, `export`) and [`crate::cli::average`].
//! - [`check`]: the quick closed-loop check (distance to the expert after 1, 5 and 20 s).

#![warn(missing_docs)]

pub mod adam;
pub mod average;
pub mod check;
pub mod checkpoint;
pub mod config;
pub mod env;
pub mod export;
pub mod net;
pub mod ppo;
pub mod train;
