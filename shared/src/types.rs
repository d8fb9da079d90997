//! What flows between the stages: detections, tracks, trajectory points.

use crate::{BBox, GroundPoint, RoadUserClass};
use serde::{Deserialize, Serialize};

/// One detected object in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// 1-based frame number (MOTChallenge convention).
    pub frame: u32,
    pub bbox: BBox,
    /// Detector confidence in [0, 1] (files may carry other scales; readers keep what is written).
    pub score: f64,
    /// `None` when the source does not say (MOT15 detections carry no class).
    pub class: Option<RoadUserClass>,
    /// Where the box maps to on the ground, once a camera has been applied.
    pub ground: Option<GroundPoint>,
}

/// A tracked object's state in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Track {
    pub id: u32,
    pub frame: u32,
    pub class: Option<RoadUserClass>,
    pub bbox: BBox,
    pub ground: Option<GroundPoint>,
    /// Ground velocity (m/s) when tracking on the ground plane.
    pub velocity: Option<(f64, f64)>,
    /// 1-σ of the ground position, metres: the square root of the mean of the two axes'
    /// variances in the tracker's Kalman covariance on the ground plane. `None` where the tracker
    /// filters in image space (the baselines) or has no camera.
    #[serde(default)]
    pub sigma_m: Option<f64>,
    /// Whether a detection was matched to the track in this frame (`false`: a row filled in by
    /// interpolation across a gap).
    #[serde(default = "observed_default")]
    pub observed: bool,
}

fn observed_default() -> bool {
    true
}

impl Track {
    /// An observed row of a tracker that filters in image space: no ground point, velocity or σ.
    pub fn in_image(id: u32, frame: u32, class: Option<RoadUserClass>, bbox: BBox) -> Self {
        Self { id, frame, class, bbox, ground: None, velocity: None, sigma_m: None, observed: true }
    }
}

/// One row of a trajectory file: an agent's state on the ground plane at one instant, in the
/// INTERACTION dataset's columns (metres, metres per second, radians).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryPoint {
    pub track_id: u32,
    pub frame_id: u32,
    pub timestamp_ms: i64,
    pub agent_type: RoadUserClass,
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub psi_rad: f64,
    pub length: f64,
    pub width: f64,
}
