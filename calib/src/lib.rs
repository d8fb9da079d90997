//! `vibe-calib`: the camera model and its solve from landmarks.
//!
//! - [`camera`]: the camera (intrinsics, Brown–Conrady distortion, pose of the ground frame) and
//!   the mappings pixel ↔ ray ↔ ground point, box → ground point for a class.
//! - [`homography`]: normalised DLT and the first K, R, t from it.
//! - [`lm`]: Levenberg–Marquardt over nalgebra.
//! - [`solve`](mod@solve): the calibration pipeline (RANSAC, LM, clarabel refinement, report, leave-one-out).
//! - [`synthetic`]: synthetic cameras and landmarks with known truth (tests and benchmark).
//! - [`qp`]: least squares under bounds and linear inequalities through `clarabel`.

#![warn(missing_docs)]

pub mod bench;
pub mod camera;
pub mod homography;
pub mod lm;
pub mod qp;
pub mod solve;
pub mod synthetic;

pub use camera::{BoxAnchor, Camera, CameraError};
pub use solve::{
    leave_one_out, solve, Calibration, Candidate, ChoiceRow, LensModel, RefineParams, Refinement, Residual, SolveError,
    SolveOptions, Suggestion,
};
