//! `vibe-trainer`: the nightly, offline side of vibe (calibration, data preparation, simulator,
//! learning, evaluation, policy export). Library first; `vibe-train` is a thin CLI over it.
//!
//! - [`doctor`]: a self-check of the trainer's native stack (libtorch through tch, clarabel).
//! - [`calibrate`]: the camera calibration command (solve, camera TOML, residual table, map PNG)
//!   and its benchmark.
//! - [`score`]: `vibe-train score`, tracking metrics of a tracker's output against ground truth.

pub mod calibrate;
pub mod doctor;
pub mod score;
pub mod sim;
