//! The simulator's scenes and traffic: the built-in roundabout with its true camera and
//! landmarks, lane centre lines, the spatial index over scene edges, and the rule-based expert.
//!
//! - [`builtin`]: the built-in default scene generated in code (map, camera, landmarks, routes).
//! - [`path`]: arc-length parameterised polylines (lane centre lines).
//! - [`grid`]: a uniform grid over scene edges for ray casting and point-in-road tests.
//! - [`collision`]: oriented boxes and their overlap test.
//! - [`expert`]: the rule-based expert that drives the built-in roundabout's traffic.
//! - [`realism`]: speed and time-gap distributions of a trajectory set (the expert's sanity check).
//! - [`record`]: recorded trajectories indexed by frame (the playback source), with checks.
//! - [`routes`]: route prototypes learnt from training trajectories (the route waypoints).
//! - [`lidar`]: the exact pseudo-LiDAR scan (static layers and other agents).
//! - [`obs`]: the observation layout and its JSON sidecar.
//! - [`world`]: the simulator core (reset to any frame, playback, policy agents, collisions, goals).
//! - [`batch`]: many environments stepped and observed in one call, in parallel.
//! - [`bench`]: `vibe-train bench sim`, agent-steps per second.
//! - [`files`]: writes the built-in scene's map, camera, landmarks and traffic files.
//! - [`vcam`]: the virtual camera: ground-truth agents → image detections with seeded faults.

#![warn(missing_docs)]

pub mod batch;
pub mod bench;
pub mod builtin;
pub mod collision;
pub mod expert;
pub mod files;
pub mod grid;
pub mod lidar;
pub mod obs;
pub mod path;
pub mod realism;
pub mod record;
pub mod routes;
pub mod vcam;
pub mod world;

pub use batch::Batch;
