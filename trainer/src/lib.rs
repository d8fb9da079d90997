//! `vibe-trainer`: the nightly, offline side of vibe (calibration, data preparation, simulator,
//! learning, evaluation, policy export). Library first; `vibe-train` is a thin CLI over it.
//!
//! - [`appearance`]: `vibe-train appearance`, the per-scene Siamese appearance embedder learnt
//!   from IOU-tracker tracklets, exported as ONNX for the edge's tracker.
//! - [`doctor`]: a self-check of the trainer's native stack (libtorch through tch, clarabel).
//! - [`cli`]: the `vibe-train` command line (parsing and dispatch; one file per command).
//! - [`calibrate`]: the camera calibration command (solve, camera TOML, residual table, map PNG)
//!   and its benchmark.
//! - [`eval`]: `vibe-train eval` and `vibe-train rollout`: held-out windows simulated with a policy,
//!   JSDs of KDEs against the data, WOSAC-style realism, rates, the real-data floor.
//! - [`learn`]: BC, GAIL, PS-GAIL and Horizon GAIL on one PPO core (tch), `vibe-train train`.
//! - [`prepare`]: `vibe-train prepare`, trajectory cleaning (kinematic limits, collisions,
//!   off-road) and the split by time into train / validation / test.
//! - [`report`]: `vibe-train report`, the HTML report (training curves, traces, metric bars).
//! - [`score`]: `vibe-train score`, tracking metrics of a tracker's output against ground truth.
//! - [`sim`]: the simulator core (recordings, pseudo-LiDAR, observations, the stepped world);
//!   [`synth`]: the synthetic world on it (built-in roundabout, expert traffic, virtual camera).

pub mod appearance;
pub mod batch;
pub mod calibrate;
pub mod cli;
pub mod doctor;
pub mod eval;
pub mod learn;
pub mod prepare;
pub mod report;
pub mod score;
pub mod sim;
pub mod synth;
