//! `vibe-sim`: the simulator core: lane centre lines, the spatial index over scene edges,
//! collisions, recordings, routes, the pseudo-LiDAR, observations and the stepped world. One
//! implementation for the trainer (`vibe-trainer`, which re-exports it as `vibe_trainer::sim`)
//! and for simulators that drive exported policies (`vibe-policy`), so the two cannot drift.
//! The synthetic world it is tested and demonstrated on (the built-in roundabout, its expert
//! traffic, the virtual camera) is the trainer's `synth`; its benchmark is `vibe-train bench sim`.
//!
//! - [`path`]: arc-length parameterised polylines (lane centre lines).
//! - [`grid`]: a uniform grid over scene edges for ray casting and point-in-road tests.
//! - [`collision`]: oriented boxes and their overlap test.
//! - [`record`]: recorded trajectories indexed by frame (the playback source), with checks.
//! - [`routes`]: route prototypes learnt from training trajectories (the route waypoints).
//! - [`lidar`]: the exact pseudo-LiDAR scan (static layers and other agents).
//! - [`ahead`]: what stands on the agent's route ahead, now and soon (gap, relative speed).
//! - [`obs`]: the observation layout and its JSON sidecar.
//! - [`shield`]: the limit on a policy's forward step from what stands on its route.
//! - [`world`]: the simulator core (reset to any frame, playback, policy agents, collisions, goals).
//! - [`batch`]: many environments stepped and observed in one call, in parallel.

#![warn(missing_docs)]

pub mod ahead;
pub mod batch;
pub mod collision;
pub mod grid;
pub mod lidar;
pub mod obs;
pub mod path;
pub mod record;
pub mod routes;
pub mod shield;
pub mod world;

pub use batch::Batch;
