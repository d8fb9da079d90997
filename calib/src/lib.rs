//! `vibe-calib`: the camera model and its solve from landmarks.
//!
//! - [`qp`]: bounded least squares through `clarabel`, the convex refinement the solve uses.

pub mod qp;
