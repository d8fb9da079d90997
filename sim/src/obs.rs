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
//! 5. (layout version 3, when [`ObsLayout::pace`] is set) the agent's pace: the mean speed of its
//!    recorded trip from the frame it took control to its recorded end, m/s (a driver's own
//!    tempo, as an IDM's desired speed is; see [`super::record::TrackRecord::pace`]).
//! 6. (layout version 4, when [`ObsLayout::path`] is set) what stands on the route ahead: the
//!    [`super::ahead::FIELDS`] (gap to the first road user on the route now and its relative
//!    speed, whether it is a pedestrian or cyclist, and the gaps to the first points of the route
//!    other road users will cover in 1, 2 and 3 s).
//!
//! The action is a displacement over one step in the agent's own frame: `(forward, left)` metres
//! along and across its heading at the start of the step.

use super::lidar::{LidarConfig, CHANNELS, CHANNEL_NAMES};
use serde::{Deserialize, Serialize};

/// How a controlled agent moves by its `(forward, left)` action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Motion {
    /// The default (and layout version 1's): the agent moves by the displacement and turns to
    /// its direction (when it is longer than 0.05 m), however sharp the turn and however slow
    /// the agent.
    #[default]
    Chord,
    /// The agent moves along the circular arc tangent to its heading through the displaced point,
    /// turning by twice the displacement's angle (a kinematic bicycle's path over one step); an
    /// arc sharper than the class's curvature limit ([`max_curvature`]) is cut to that limit over
    /// the displacement's length. A car cannot slide sideways or spin on the spot. (Measured
    /// worse than `Chord` on tracked data whose first headings are wrong: BENCHMARKS.md.)
    Arc,
}

/// The sharpest path a vehicle class can drive, 1/m (a car's turning radius about 4 m).
pub fn max_curvature(class: vibe_shared::RoadUserClass) -> f64 {
    use vibe_shared::RoadUserClass as C;
    match class {
        C::Bus | C::Truck => 1.0 / 8.0,
        C::Bicycle => 1.0 / 2.0,
        C::Pedestrian => f64::INFINITY,
        _ => 1.0 / 4.0,
    }
}

/// One step of [`Motion::Arc`]: the displacement actually driven `(forward, left)` in the agent's
/// frame at the step's start and the heading change, for the action `(f, l)` and the curvature
/// limit `kappa_max` (1/m). Reversing (`f < 0`) follows the mirrored arc.
pub fn arc_step(f: f64, l: f64, kappa_max: f64) -> (f64, f64, f64) {
    if f < 0.0 {
        let (a, b, d) = arc_step(-f, -l, kappa_max);
        return (-a, -b, d);
    }
    let d2 = f * f + l * l;
    if d2 < 1e-18 {
        return (0.0, 0.0, 0.0);
    }
    let kappa = 2.0 * l / d2;
    if kappa.abs() <= kappa_max {
        // the arc through (f, l): heading change twice the chord's angle
        return (f, l, 2.0 * l.atan2(f));
    }
    let k = kappa_max.copysign(kappa);
    let dpsi = k * d2.sqrt();
    (dpsi.sin() / k, (1.0 - dpsi.cos()) / k, dpsi)
}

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
/// Version 2 added the route waypoints, version 3 the pace, version 4 the path ahead, version 5
/// the rule of priority in the path ahead ([`ObsLayout::path_priority`]).
pub const LAYOUT_VERSION: u32 = 5;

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
    /// The motion model of the actions (layout version 1: [`Motion::Chord`]).
    #[serde(default)]
    pub motion: Motion,
    /// Whether the observation ends with the agent's pace (layout version 3).
    #[serde(default)]
    pub pace: bool,
    /// With the pace: the median pace of the recording's vehicles over their whole tracks, m/s,
    /// for a simulator that drives an agent without a recording (in the sidecar).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pace_default_mps: Option<f64>,
    /// Whether the observation ends with what stands on the route ahead ([`super::ahead`],
    /// layout version 4).
    #[serde(default)]
    pub path: bool,
    /// With the path ahead: its `path_gap_Ns` leave out the vehicles the agent gets ahead of
    /// ([`super::ahead::features`]' `priority`; layout version 5). Not written when off, so the
    /// layouts of earlier versions read and write as before.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub path_priority: bool,
    /// With the path ahead: the policy's forward step is limited by the shield
    /// ([`super::shield`]; the exported graph applies it). Not written when off; the observation
    /// itself is the same with or without it.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub shield: bool,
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
        SCALARS.len() + self.exit_ids.len() + self.route_len() + usize::from(self.pace) + self.path_len()
    }

    /// Values of the path-ahead block.
    pub fn path_len(&self) -> usize {
        usize::from(self.path) * super::ahead::LEN
    }

    /// Offset of the path-ahead block (the last values) in an observation, when the layout has it.
    pub fn path_offset(&self) -> Option<usize> {
        self.path.then(|| self.route_offset() + self.route_len() + usize::from(self.pace))
    }

    /// Values of the route waypoints (two per waypoint).
    pub fn route_len(&self) -> usize {
        2 * self.route_ahead_m.len()
    }

    /// Offset of the route waypoints in an observation.
    pub fn route_offset(&self) -> usize {
        self.lidar_len() + SCALARS.len() + self.exit_ids.len()
    }

    /// Offset of the pace (the last value) in an observation, when the layout has it.
    pub fn pace_offset(&self) -> Option<usize> {
        self.pace.then(|| self.route_offset() + self.route_len())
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
            layout_version: match (self.route_ahead_m.is_empty(), self.pace, self.path) {
                (_, _, true) if self.path_priority => 5,
                (_, _, true) => 4,
                (_, true, false) => 3,
                (false, false, false) => 2,
                (true, false, false) => 1,
            },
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
                pace: self.pace_offset().map(|offset| SidecarPace {
                    offset,
                    default_mps: self.pace_default_mps,
                    fields: vec![SidecarField {
                        name: "pace".into(),
                        meaning: "m/s: the mean speed the agent keeps from the step it takes control to its goal \
                                  (in training, its recorded path length over the recorded time, the path sampled \
                                  once a second); constant over an agent's episode, a driver's own tempo as an IDM's \
                                  desired speed is; for an agent without a recording use default_mps, the training data's median"
                            .into(),
                    }],
                }),
                path_ahead: self.path_offset().map(|offset| SidecarSpan {
                    offset,
                    fields: super::ahead::FIELDS
                        .iter()
                        .map(|(n, m)| SidecarField { name: (*n).into(), meaning: (*m).into() })
                        .collect(),
                }),
                path_ahead_rule: self.path.then(|| {
                    format!(
                        "the route ahead is the route waypoints' path (the same rule as route_waypoints) sampled at {} \
                         evenly spaced points P_i from the agent's progress (i = 0, 0 m) out to range_m; every other road \
                         user present counts (replayed or driven; velocity: a driven agent's last displacement / dt); its \
                         box is on the route at the first sample P_i whose distance to the box's nearest point Q is at \
                         most the agent's half width + {} m; its gap = distance of P_i along the route + max(0, (Q - P_i) \
                         along the route's direction at P_i) - half the agent's length, clamped to [0, range_m], / range_m; \
                         path_gap is the smallest gap; the path_gap_Ns move every other box by its velocity times each of \
                         {:?} s first{}",
                        super::ahead::SAMPLES,
                        super::ahead::MARGIN_M,
                        super::ahead::HORIZONS_S,
                        if self.path_priority {
                            format!(
                                "; priority (layout version 5): a vehicle (not a pedestrian or cyclist) not on the route now is \
                                 left out of the path_gap_Ns when, moved by its velocity every {} s, its box first comes onto \
                                 the route at time tau and gap g with max(0, g - half the agent's length) / max(speed, {}) + {} < tau",
                                super::ahead::PRIORITY_STEP_S,
                                super::ahead::PRIORITY_MIN_SPEED,
                                super::ahead::PRIORITY_MARGIN_S
                            )
                        } else {
                            String::new()
                        }
                    )
                }),
            },
            action: SidecarAction {
                length: 2,
                fields: vec![
                    SidecarField { name: "forward".into(), meaning: "metres along the heading over one step".into() },
                    SidecarField { name: "left".into(), meaning: "metres across the heading (to the left)".into() },
                ],
                shield: (self.path && self.shield).then(|| {
                    format!(
                        "applied inside the exported graph, after the network: with g = path_gap * range_m, v_l = \
                         max(0, speed + path_relative_speed) and g_k = path_gap_ks * range_m for k = 1..{n}, v_max is \
                         the least of sqrt(v_l^2 + 2 * {b} * max(0, g - {s})) and each sqrt(2 * {b} * max(0, g_k - \
                         {s})), a gap of 1 limiting nothing; a forward displacement above v_max * dt is scaled down, \
                         forward and left by the same factor; the output is what the agent drives",
                        n = super::shield::SOON_HORIZONS,
                        b = super::shield::BRAKE_MPS2,
                        s = super::shield::STANDSTILL_M
                    )
                }),
                motion_model: match self.motion {
                    Motion::Chord => "chord: position += rotate(heading) * (forward, left); heading = direction of \
                                      the displacement when it is longer than 0.05 m, else unchanged; velocity = \
                                      displacement / dt"
                        .into(),
                    Motion::Arc => "arc: the agent drives along the circular arc tangent to its heading through \
                                    (forward, left) and its heading turns by 2*atan2(left, forward); when that arc's \
                                    curvature 2*left/(forward^2+left^2) exceeds the class limit (car 0.25 1/m, bus and \
                                    truck 0.125, bicycle 0.5) it drives hypot(forward, left) metres along the arc of \
                                    the limit curvature instead; reversing (forward < 0) mirrors this; velocity = \
                                    displacement / dt"
                        .into(),
                },
            },
        }
    }
}

/// The simulator's rules a runtime needs beside the layout, as the sidecar's `simulator` key
/// carries them: when a goal counts as reached and a vehicle as off-road.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimRules {
    /// A recorded end this near an exit makes that exit the goal, metres.
    pub exit_match_m: f64,
    /// The goal is reached within this distance of its region, metres.
    pub goal_radius_m: f64,
    /// A vehicle's centre this far beyond the drivable surface is off-road, metres.
    pub offroad_tolerance_m: f64,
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
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pace: Option<SidecarPace>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub path_ahead: Option<SidecarSpan>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub path_ahead_rule: Option<String>,
}

/// The pace block of the sidecar.
#[derive(Debug, Clone, Serialize)]
#[allow(missing_docs)]
pub struct SidecarPace {
    pub offset: usize,
    pub fields: Vec<SidecarField>,
    /// The training data's median pace, for an agent without a recording.
    pub default_mps: Option<f64>,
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
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shield: Option<String>,
    pub motion_model: String,
}

/// One named value.
#[derive(Debug, Clone, Serialize)]
#[allow(missing_docs)]
pub struct SidecarField {
    pub name: String,
    pub meaning: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arc_steps_follow_circles_and_respect_the_curvature_limit() {
        assert_eq!(arc_step(1.0, 0.0, 0.25), (1.0, 0.0, 0.0));
        // a point on a circle of radius 10 m tangent to the heading: the arc reaches it, turning θ
        let (r, theta) = (10.0f64, 0.2f64);
        let (f, l) = (r * theta.sin(), r * (1.0 - theta.cos()));
        let (a, b, d) = arc_step(f, l, 0.25);
        assert_eq!((a, b), (f, l));
        assert!((d - theta).abs() < 1e-12, "{d}");
        // a sideways creep: cut to the limit, so it cannot spin on the spot
        let (a, b, d) = arc_step(0.01, 0.01, 0.25);
        assert!((d - 0.25 * 0.02f64.hypot(0.0) / 2f64.sqrt()).abs() < 1e-12, "{d}");
        assert!(a > 0.0 && b > 0.0 && b < a);
        // reversing mirrors
        let (a, b, d) = arc_step(-f, l, 0.25);
        assert!((a + f).abs() < 1e-12 && (b - l).abs() < 1e-12 && (d + theta).abs() < 1e-12, "{a} {b} {d}");
        assert_eq!(arc_step(0.0, 0.0, 0.25), (0.0, 0.0, 0.0));
    }
}
