//! The synthetic world vibe is demonstrated and tested on, built on the simulator core
//! ([`crate::sim`]): the built-in roundabout with its true camera and landmarks, the rule-based
//! expert that drives its traffic, the files `vibe-train scene builtin` writes, and the virtual
//! camera that turns the traffic into detections.
//!
//! - [`builtin`]: the built-in default scene generated in code (map, camera, landmarks, routes).
//! - [`expert`]: the rule-based expert that drives the built-in roundabout's traffic.
//! - [`realism`]: speed and time-gap distributions of a trajectory set (the expert's sanity check).
//! - [`files`]: writes the built-in scene's map, camera, landmarks and traffic files.
//! - [`vcam`]: the virtual camera: ground-truth agents → image detections with seeded faults.

#![warn(missing_docs)]

pub mod builtin;
pub mod expert;
pub mod files;
pub mod realism;
pub mod vcam;
