//! `vibe-trainer`: the nightly, offline side of vibe (calibration, data preparation, simulator,
//! learning, evaluation, policy export). Library first; `vibe-train` is a thin CLI over it.
//!
//! - [`doctor`]: a self-check of the trainer's native stack (libtorch through tch, clarabel).
//! - [`calibrate`]: the camera calibration command (solve, camera TOML, residual table, map PNG)
//!   and its benchmark.
//! - [`learn`]: BC, GAIL, PS-GAIL and Horizon GAIL on one PPO core (tch), `vibe-train train`.
//! - [`prepare`]: `vibe-train prepare`, trajectory cleaning (kinematic limits, collisions,
//!   off-road) and the split by time into train / validation / test.
//! - [`score`]: `vibe-train score`, tracking metrics of a tracker's output against ground truth.

pub mod calibrate;
pub mod doctor;
pub mod learn;
pub mod prepare;
pub mod score;
pub mod sim;
