//! `vibe-trainer`: the nightly, offline side of vibe (calibration, data preparation, simulator,
//! learning, evaluation, policy export). Library first; `vibe-train` is a thin CLI over it.
//!
//! - [`doctor`]: a self-check of the trainer's native stack (libtorch through tch, clarabel).

pub mod doctor;
