//! Evaluation as in the paper, and beyond: simulated held-out windows against the data.
//!
//! - [`kde`]: binned Gaussian KDEs on fixed grids and the Jensen–Shannon divergence (log 2).
//! - [`metrics`]: the features of a window's trajectories (speed, occupancy, joint
//!   velocity-occupancy; WOSAC-style acceleration, yaw rate, nearest object, time to collision,
//!   collision, off-road), their JSDs, the realism score and the rates — bandwidths, grids and
//!   weights are documented there.
//! - [`protocol`]: windows of held-out data, every vehicle driven by a [`protocol::Driver`]
//!   (a learnt policy, the expert replay or the do-nothing baseline), rollouts written as CSV,
//!   the real-data floor, statistics over windows and seeds.
//! - [`run`]: [`run::evaluate`] an [`run::EvalRequest`]: model selection on the validation split,
//!   the test windows, eval.json and eval.md.
//! - the commands: [`crate::cli::eval`] (`vibe-train eval` and `vibe-train rollout`).

#![warn(missing_docs)]

pub mod kde;
pub mod metrics;
pub mod protocol;
pub mod run;
