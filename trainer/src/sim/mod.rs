//! The simulator's scenes and traffic: the built-in roundabout with its true camera and
//! landmarks, lane centre lines, the spatial index over scene edges, and the rule-based expert.
//!
//! - [`builtin`]: the built-in default scene generated in code (map, camera, landmarks, routes).
//! - [`path`]: arc-length parameterised polylines (lane centre lines).
//! - [`grid`]: a uniform grid over scene edges for ray casting and point-in-road tests.
//! - [`collision`]: oriented boxes and their overlap test.
//! - [`expert`]: the rule-based expert that drives the built-in roundabout's traffic.
//! - [`realism`]: speed and time-gap distributions of a trajectory set (the expert's sanity check).
//! - [`files`]: writes the built-in scene's map, camera, landmarks and traffic files.

#![warn(missing_docs)]

pub mod builtin;
pub mod collision;
pub mod expert;
pub mod files;
pub mod grid;
pub mod path;
pub mod realism;
