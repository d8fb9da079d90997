//! `vibe-shared`: the vocabulary every vibe crate speaks, and every file format, once.
//!
//! - [`class`]: road-user classes and their default heights above the ground.
//! - [`geom`]: typed image and ground points, boxes.
//! - [`types`]: detections, tracks and trajectory points.
//! - [`formats`]: readers, writers and validation for MOTChallenge text, trajectory CSV
//!   (INTERACTION columns), landmarks CSV, camera TOML, scene GeoJSON and TOML configuration.
//! - [`mot_metrics`]: multi-object tracking metrics (CLEAR-MOT, IDF1, HOTA) as py-motmetrics and
//!   TrackEval compute them.
//! - [`onnx`]: a small writer of ONNX models (the trainer exports policies with it).
//! - [`output`]: safe output files (temporary file, fsync, rename; devices and inputs refused)
//!   and a standard output that never panics.
//! - [`rng`]: the seeded generator (SplitMix64) every random choice uses.
//! - [`motion`]: the heading of a track from its velocity (one rule for edge and trainer).
//! - [`reference`](mod@reference): where the project's read-only reference data (`../shared/`) lives.
//!
//! For tests only (feature `test-support`, which only dev-dependencies turn on):
//! - `alloc_count`: a counting allocator that proves a hot loop allocates nothing.
//! - `testdata`: the reference data a test needs, or a skip line (a failure under `CI=true`).
//!
//! Nothing here knows of ort, opencv, tch or iceoryx2.

#[cfg(feature = "test-support")]
pub mod alloc_count;
pub mod class;
pub mod doctor;
pub mod error;
pub mod files;
pub mod formats;
pub mod geom;
pub mod mot_metrics;
pub mod motion;
pub mod onnx;
pub mod output;
pub mod reference;
pub mod rng;
#[cfg(any(test, feature = "test-support"))]
pub mod testdata;
pub mod types;

pub use class::RoadUserClass;
pub use error::{FormatError, Location};
pub use geom::{BBox, GroundPoint, ImagePoint};
pub use types::{Detection, Track, TrajectoryPoint};
