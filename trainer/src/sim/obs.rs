//! The observation layout, documented once: the simulator writes observations in this layout,
//! the learners read it, and policy export writes it next to the ONNX file as a JSON sidecar.
//!
//! One observation is a flat `f32` vector:
//! 1. the LiDAR stack, `stack × CHANNELS × beams` values: the last `stack` scans, oldest first;
//!    within a scan channel-major (all beams of channel 0, then channel 1, …); beam `j` points at
//!    `heading + 2π j / beams` (beam 0 straight ahead, counter-clockwise). A policy reads it as
//!    `stack × CHANNELS` input channels over `beams` positions (the paper's 1×1 convolutions).
//! 2. the scalars of [`SCALARS`];
//! 3. a one-hot of the goal exit over the scene's exits sorted by id (all zero when the goal is
//!    not an exit but the recorded end point);
//! 4. (layout version 2, when [`ObsLayout::route_ahead_m`] is not empty) the route waypoints:
//!    for each distance `d` of [`ObsLayout::route_ahead_m`], the point `d` metres ahead of the
//!    agent's progress along its route to the goal ([`super::routes`]), as `(forward, left)`
//!    metres in the agent's frame; without a route, the point `d` metres along the straight line
//!    from the agent to its goal region's nearest point.
//!
//! The action is a displacement over one step in the agent's own frame: `(forward, left)` metres
//! along and across its heading at the start of the step.

use super::lidar::{LidarConfig, CHANNELS, CHANNEL_NAMES};
use serde::Serialize;

/// The scalar features after the LiDAR stack, with their units.
pub const SCALARS: [(&str, &str); 6] = [
    ("heading_cos", "cos of the heading in the scene frame"),
    ("heading_sin", "sin of the heading in the scene frame"),
    ("speed", "m/s over the last step"),
    ("goal_distance", "m from the centre to the goal region"),
    ("goal_bearing_cos", "cos of the direction to the goal region, in the agent's frame"),
    ("goal_bearing_sin", "sin of the direction to the goal region, in the agent's frame"),
];

/// Version of the layout written to sidecars; bump on any change of meaning or order.
/// Version 2 added the route waypoints.
pub const LAYOUT_VERSION: u32 = 2;

/// The distances ahead along the route of the waypoints in an observation, metres.
pub const ROUTE_AHEAD_M: [f64; 8] = [1.0, 2.5, 4.5, 7.0, 10.0, 14.0, 19.0, 25.0];

/// Sizes of the parts of an observation.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct ObsLayout {
    /// The LiDAR beam pattern.
    pub lidar: LidarConfig,
    /// Scans stacked.
    pub stack: usize,
    /// The scene's exit ids, sorted (the one-hot's order).
    pub exit_ids: Vec<u32>,
    /// Seconds per step.
    pub dt: f64,
    /// Distances ahead of the route waypoints, metres (empty: none, layout version 1).
    #[serde(default)]
    pub route_ahead_m: Vec<f64>,
}

impl ObsLayout {
    /// Values per scan.
    pub fn scan_len(&self) -> usize {
        CHANNELS * self.lidar.beams
    }

    /// Values of the LiDAR stack.
    pub fn lidar_len(&self) -> usize {
        self.stack * self.scan_len()
    }

    /// Input channels of the stack as a policy sees it (`stack × CHANNELS`).
    pub fn lidar_channels(&self) -> usize {
        self.stack * CHANNELS
    }

    /// Values after the stack (scalars, the exit one-hot and the route waypoints).
    pub fn tail_len(&self) -> usize {
        SCALARS.len() + self.exit_ids.len() + self.route_len()
    }

    /// Values of the route waypoints (two per waypoint).
    pub fn route_len(&self) -> usize {
        2 * self.route_ahead_m.len()
    }

    /// Offset of the route waypoints in an observation.
    pub fn route_offset(&self) -> usize {
        self.lidar_len() + SCALARS.len() + self.exit_ids.len()
    }

    /// Values per observation.
    pub fn len(&self) -> usize {
        self.lidar_len() + self.tail_len()
    }

    /// Whether an observation is empty (never, for a valid layout).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The JSON sidecar describing this layout (and the action) for simulators loading a policy.
    pub fn sidecar(&self) -> Sidecar {
        Sidecar {
            layout_version: if self.route_ahead_m.is_empty() { 1 } else { LAYOUT_VERSION },
            dt_s: self.dt,
            observation: SidecarObservation {
                length: self.len(),
                lidar: SidecarLidar {
                    offset: 0,
                    shape: [self.stack, CHANNELS, self.lidar.beams],
                    order: "stack (oldest scan first), channel, beam; beam j points at heading + 2*pi*j/beams, \
                            counter-clockwise, beam 0 straight ahead"
                        .into(),
                    beams: self.lidar.beams,
                    range_m: self.lidar.range,
                    channels: CHANNEL_NAMES
                        .iter()
                        .zip([
                            "distance to the nearest road or obstacle edge / range_m; 1 = none in range",
                            "distance to the nearest crosswalk edge / range_m; 1 = none in range",
                            "distance to the nearest other agent's box / range_m; 1 = none in range",
                            "that agent's velocity relative to ours along the beam, m/s (negative = closing); 0 = none",
                        ])
                        .map(|(n, m)| SidecarField { name: (*n).into(), meaning: m.into() })
                        .collect(),
                },
                scalars: SidecarSpan {
                    offset: self.lidar_len(),
                    fields: SCALARS
                        .iter()
                        .map(|(n, m)| SidecarField { name: (*n).into(), meaning: (*m).into() })
                        .collect(),
                },
                goal_exit_one_hot: SidecarOneHot {
                    offset: self.lidar_len() + SCALARS.len(),
                    exit_ids: self.exit_ids.clone(),
                    meaning: "1 at the goal exit's index (exits sorted by id); all 0 when the goal is the \
                              recorded end point rather than an exit"
                        .into(),
                },
                route_waypoints: (!self.route_ahead_m.is_empty()).then(|| SidecarRoute {
                    offset: self.route_offset(),
                    ahead_m: self.route_ahead_m.clone(),
                    order: "for each distance d of ahead_m: (forward, left) metres, in the agent's frame".into(),
                    meaning: "the point d metres ahead of the agent's progress along its route to the goal exit \
                              (the routes of the sidecar: the route ending at the goal exit nearest the agent when \
                              it took control, distance plus 4 m per radian of heading disagreement; progress = \
                              projection on the route within 3 m back and 15 m ahead of the last; past the route's \
                              end, straight on along its last heading); without a route, d metres along the \
                              straight line to the goal region's nearest point"
                        .into(),
                }),
            },
            action: SidecarAction {
                length: 2,
                fields: vec![
                    SidecarField { name: "forward".into(), meaning: "metres along the heading over one step".into() },
                    SidecarField { name: "left".into(), meaning: "metres across the heading (to the left)".into() },
                ],
                motion_model:
                    "position += rotate(heading) * (forward, left); heading = direction of the \
                               displacement when it is longer than 0.05 m, else unchanged; velocity = displacement / dt"
                        .into(),
            },
        }
    }
}

/// The sidecar document (serialised as JSON).
#[derive(Debug, Clone, Serialize)]
#[allow(missing_docs)]
pub struct Sidecar {
    pub layout_version: u32,
    pub dt_s: f64,
    pub observation: SidecarObservation,
    pub action: SidecarAction,
}

/// The observation part of the sidecar.
#[derive(Debug, Clone, Serialize)]
#[allow(missing_docs)]
pub struct SidecarObservation {
    pub length: usize,
    pub lidar: SidecarLidar,
    pub scalars: SidecarSpan,
    pub goal_exit_one_hot: SidecarOneHot,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub route_waypoints: Option<SidecarRoute>,
}

/// The route waypoints block of the sidecar.
#[derive(Debug, Clone, Serialize)]
#[allow(missing_docs)]
pub struct SidecarRoute {
    pub offset: usize,
    pub ahead_m: Vec<f64>,
    pub order: String,
    pub meaning: String,
}

/// The LiDAR block of the sidecar.
#[derive(Debug, Clone, Serialize)]
#[allow(missing_docs)]
pub struct SidecarLidar {
    pub offset: usize,
    pub shape: [usize; 3],
    pub order: String,
    pub beams: usize,
    pub range_m: f64,
    pub channels: Vec<SidecarField>,
}

/// A named run of values in the sidecar.
#[derive(Debug, Clone, Serialize)]
#[allow(missing_docs)]
pub struct SidecarSpan {
    pub offset: usize,
    pub fields: Vec<SidecarField>,
}

/// The exit one-hot in the sidecar.
#[derive(Debug, Clone, Serialize)]
#[allow(missing_docs)]
pub struct SidecarOneHot {
    pub offset: usize,
    pub exit_ids: Vec<u32>,
    pub meaning: String,
}

/// The action part of the sidecar.
#[derive(Debug, Clone, Serialize)]
#[allow(missing_docs)]
pub struct SidecarAction {
    pub length: usize,
    pub fields: Vec<SidecarField>,
    pub motion_model: String,
}

/// One named value.
#[derive(Debug, Clone, Serialize)]
#[allow(missing_docs)]
pub struct SidecarField {
    pub name: String,
    pub meaning: String,
}
