//! The built-in default scene: a four-arm single-lane roundabout with crosswalks on each arm and
//! numbered exits, the true camera on a pole near the east arm, landmarks with their true
//! positions, and the lane centre lines of every (entry, exit) route.
//!
//! Frame: the roundabout's centre is the origin, x east, y north, metres. Arms point east (exit
//! 1), north (2), west (3) and south (4); traffic keeps right and circulates counter-clockwise.

use crate::sim::path::{bezier, Path};
use nalgebra::Vector3;
use std::f64::consts::{FRAC_PI_2, TAU};
use vibe_calib::camera::look_rotation;
use vibe_calib::Camera;
use vibe_shared::formats::camera::{Distortion, ImageSize, Intrinsics};
use vibe_shared::formats::landmarks::Landmark;
use vibe_shared::formats::scene::{Exit, ExitGeometry, Polygon, Scene};
use vibe_shared::GroundPoint;

/// Radius of the central island, metres.
pub const ISLAND_RADIUS: f64 = 8.0;
/// Width of every lane (the circulating lane and each arm's entry and exit lane), metres.
pub const LANE_WIDTH: f64 = 4.0;
/// Radius of the circulating lane's centre line, metres.
pub const RING_RADIUS: f64 = ISLAND_RADIUS + 0.5 * LANE_WIDTH;
/// Outer radius of the circulating carriageway, metres.
pub const RING_OUTER: f64 = ISLAND_RADIUS + LANE_WIDTH;
/// Distance from the centre to the end of each arm (where agents enter and leave), metres.
pub const ARM_LENGTH: f64 = 60.0;
/// Road beyond the arm ends (where cars appear and leave), metres: the drivable surface does not
/// stop exactly where agents enter, so a small move backwards at the spawn is not off-road.
pub const ROAD_RUNOUT: f64 = 10.0;
/// Distance from the centre to the middle of each arm's crosswalk, metres.
pub const CROSSWALK_AT: f64 = 20.0;
/// Width of a crosswalk along the arm, metres.
pub const CROSSWALK_WIDTH: f64 = 3.0;
/// Where pedestrians wait, as an offset from the arm's axis (both kerbs), metres.
pub const SIDEWALK_OFFSET: f64 = 6.0;
/// Distance from the centre where a lane leaves its arm's straight part for the ring, metres.
pub const TRANSITION_AT: f64 = 16.0;
/// Angle between an arm's axis and the point where its entry joins (and its exit leaves) the
/// ring, radians.
pub const MERGE_ANGLE: f64 = 30.0 * std::f64::consts::PI / 180.0;
/// Distance from the centre of an entering car's yield line, metres.
pub const YIELD_RADIUS: f64 = 13.0;
/// Number of arms.
pub const ARMS: usize = 4;
/// Names of the arms, by index.
pub const ARM_NAMES: [&str; ARMS] = ["east", "north", "west", "south"];

/// The axis angle of arm `k` (radians from +x).
pub fn arm_angle(k: usize) -> f64 {
    k as f64 * FRAC_PI_2
}

/// The point `along` metres out along arm `k` and `offset` metres to the left of its axis (seen
/// looking outwards).
pub fn arm_point(k: usize, along: f64, offset: f64) -> GroundPoint {
    let (s, c) = arm_angle(k).sin_cos();
    GroundPoint::new(along * c - offset * s, along * s + offset * c)
}

/// The exit id of arm `k` (1-based: exit 1 is the east arm).
pub fn exit_id(k: usize) -> u32 {
    k as u32 + 1
}

fn circle(radius: f64, n: usize) -> Vec<GroundPoint> {
    (0..n)
        .map(|i| {
            let a = TAU * i as f64 / n as f64;
            GroundPoint::new(radius * a.cos(), radius * a.sin())
        })
        .collect()
}

fn rect(k: usize, along: (f64, f64), offset: (f64, f64)) -> Polygon {
    Polygon::new(vec![
        arm_point(k, along.0, offset.0),
        arm_point(k, along.1, offset.0),
        arm_point(k, along.1, offset.1),
        arm_point(k, along.0, offset.1),
    ])
}

/// The scene map: one road polygon (the union of the ring and the arms, the island as a hole),
/// one crosswalk per arm, one exit line per arm across its outbound lane, and the island and the
/// camera pole as obstacles.
pub fn scene() -> Scene {
    let half = LANE_WIDTH;
    // where an arm's edge meets the outer circle of the ring
    let meet = (RING_OUTER * RING_OUTER - half * half).sqrt();
    let edge_angle = (half / meet).atan();
    let mut exterior = Vec::new();
    for k in 0..ARMS {
        exterior.push(arm_point(k, meet, -half));
        exterior.push(arm_point(k, ARM_LENGTH + ROAD_RUNOUT, -half));
        exterior.push(arm_point(k, ARM_LENGTH + ROAD_RUNOUT, half));
        exterior.push(arm_point(k, meet, half));
        let (a0, a1) = (arm_angle(k) + edge_angle, arm_angle(k + 1) - edge_angle);
        let n = 16;
        for i in 1..n {
            let a = a0 + (a1 - a0) * i as f64 / n as f64;
            exterior.push(GroundPoint::new(RING_OUTER * a.cos(), RING_OUTER * a.sin()));
        }
    }
    let island = circle(ISLAND_RADIUS, 64);
    let road = Polygon { exterior, holes: vec![island.clone()] };
    let h = 0.5 * CROSSWALK_WIDTH;
    let crosswalks = (0..ARMS).map(|k| rect(k, (CROSSWALK_AT - h, CROSSWALK_AT + h), (-half, half))).collect();
    let exits = (0..ARMS)
        .map(|k| Exit {
            id: exit_id(k),
            name: Some(format!("{} exit", ARM_NAMES[k])),
            geometry: ExitGeometry::Line(vec![arm_point(k, ARM_LENGTH, 0.0), arm_point(k, ARM_LENGTH, -half)]),
        })
        .collect();
    let p = POLE;
    let pole = Polygon::new(vec![
        GroundPoint::new(p.x - 0.15, p.y - 0.15),
        GroundPoint::new(p.x + 0.15, p.y - 0.15),
        GroundPoint::new(p.x + 0.15, p.y + 0.15),
        GroundPoint::new(p.x - 0.15, p.y + 0.15),
    ]);
    Scene {
        name: Some("vibe built-in roundabout".into()),
        road: vec![road],
        crosswalks,
        exits,
        obstacles: vec![Polygon::new(island), pole],
    }
}

/// Where the camera pole stands: beside the east arm, south kerb.
pub const POLE: GroundPoint = GroundPoint::new(26.0, -8.0);
/// Height of the camera above the ground, metres.
pub const CAMERA_HEIGHT: f64 = 10.0;

/// The true camera: 1280×720, a wide lens (f = 820 px, about 88° across, k1 = −0.3, k2 = 0.1),
/// 10 m up the pole, looking towards the roundabout 32° below the horizon.
pub fn camera() -> Camera {
    let image = ImageSize { width: 1280, height: 720 };
    let yaw = (-POLE.y).atan2(-POLE.x - 4.0);
    Camera::from_centre(
        image,
        Intrinsics { fx: 820.0, fy: 820.0, cx: 639.5, cy: 359.5 },
        Distortion { k1: -0.3, k2: 0.1, ..Distortion::default() },
        look_rotation(yaw, 32f64.to_radians()),
        Vector3::new(POLE.x, POLE.y, CAMERA_HEIGHT),
    )
}

/// Distinctive ground features of the scene (crosswalk corners, island points, kerb corners,
/// arm edges), named.
pub fn features() -> Vec<(String, GroundPoint)> {
    let mut out = Vec::new();
    let h = 0.5 * CROSSWALK_WIDTH;
    let meet = (RING_OUTER * RING_OUTER - LANE_WIDTH * LANE_WIDTH).sqrt();
    for (k, n) in ARM_NAMES.iter().enumerate() {
        for (a, an) in [(CROSSWALK_AT - h, "inner"), (CROSSWALK_AT + h, "outer")] {
            for (o, on) in [(LANE_WIDTH, "left"), (-LANE_WIDTH, "right")] {
                out.push((format!("{n}_crosswalk_{an}_{on}"), arm_point(k, a, o)));
            }
        }
        out.push((format!("{n}_kerb_left"), arm_point(k, meet, LANE_WIDTH)));
        out.push((format!("{n}_kerb_right"), arm_point(k, meet, -LANE_WIDTH)));
        out.push((format!("{n}_island"), arm_point(k, ISLAND_RADIUS, 0.0)));
        for a in [30.0, 40.0, 50.0] {
            out.push((format!("{n}_edge_left_{a}"), arm_point(k, a, LANE_WIDTH)));
            out.push((format!("{n}_edge_right_{a}"), arm_point(k, a, -LANE_WIDTH)));
        }
    }
    out
}

/// The landmarks a person would mark on this camera's image: every feature that the true
/// camera sees inside the image (2 % margin) and within 60 m, with its exact pixel.
pub fn landmarks(cam: &Camera) -> Vec<Landmark> {
    let (w, h) = (cam.image.width as f64, cam.image.height as f64);
    let foot = GroundPoint::new(cam.centre().x, cam.centre().y);
    features()
        .into_iter()
        .filter(|(_, g)| g.distance(foot) <= 60.0)
        .filter_map(|(name, g)| {
            let p = cam.project_ground(g, 0.0).ok()?;
            let inside = p.u >= 0.02 * w && p.u <= 0.98 * w && p.v >= 0.02 * h && p.v <= 0.98 * h;
            // a point beyond the lens model's monotonic region would fold back into the image
            let c = cam.to_camera(&Vector3::new(g.x, g.y, 0.0));
            let r = (c.x / c.z).hypot(c.y / c.z);
            (inside && r < 1.2).then_some(Landmark { name, image: p, ground: g })
        })
        .collect()
}

/// Which part of the road network a route piece runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Segment {
    /// Arm `k`'s entry lane, from the arm's end to the ring.
    Entry(usize),
    /// The circulating lane, a closed loop measured counter-clockwise from +x.
    Ring,
    /// Arm `k`'s exit lane, from the ring to the arm's end.
    Exit(usize),
}

/// One piece of a route: `len` metres of `segment` starting at `from` (segment coordinates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Piece {
    /// The segment.
    pub segment: Segment,
    /// Segment coordinate where the piece starts, metres.
    pub from: f64,
    /// Route arc length where the piece starts, metres.
    pub route_from: f64,
    /// Length, metres.
    pub len: f64,
}

/// A route through the roundabout from one arm to another.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// The arm it enters from.
    pub entry: usize,
    /// The arm it leaves by.
    pub exit: usize,
    /// The lane centre line.
    pub path: Path,
    /// Entry, ring and exit pieces, in order.
    pub pieces: [Piece; 3],
    /// Route arc length of the yield line (where an entering car's front waits).
    pub yield_s: f64,
    /// Crosswalks crossed: (arm, route arc length where the lane enters it, where it leaves it).
    pub crosswalks: Vec<(usize, f64, f64)>,
}

/// Length of the circulating lane's centre line, metres.
pub fn ring_length() -> f64 {
    TAU * RING_RADIUS
}

/// Ring coordinate (metres counter-clockwise from +x) of the angle `a`.
pub fn ring_coord(a: f64) -> f64 {
    RING_RADIUS * a.rem_euclid(TAU)
}

fn entry_points(k: usize) -> Vec<GroundPoint> {
    let o = 0.5 * LANE_WIDTH;
    let p0 = arm_point(k, TRANSITION_AT, o);
    let a = arm_angle(k) + MERGE_ANGLE;
    let p3 = GroundPoint::new(RING_RADIUS * a.cos(), RING_RADIUS * a.sin());
    let chord = p0.distance(p3) / 2.5;
    let inward = arm_point(k, -chord, 0.0);
    let p1 = GroundPoint::new(p0.x + inward.x, p0.y + inward.y);
    let p2 = GroundPoint::new(p3.x + chord * a.sin(), p3.y - chord * a.cos());
    let mut pts: Vec<GroundPoint> = (0..=44).map(|i| arm_point(k, ARM_LENGTH - i as f64, o)).collect();
    pts.extend(bezier(p0, p1, p2, p3, 24).into_iter().skip(1));
    pts
}

fn exit_points(k: usize) -> Vec<GroundPoint> {
    let o = -0.5 * LANE_WIDTH;
    let a = arm_angle(k) - MERGE_ANGLE;
    let p0 = GroundPoint::new(RING_RADIUS * a.cos(), RING_RADIUS * a.sin());
    let p3 = arm_point(k, TRANSITION_AT, o);
    let chord = p0.distance(p3) / 2.5;
    let p1 = GroundPoint::new(p0.x - chord * a.sin(), p0.y + chord * a.cos());
    let outward = arm_point(k, chord, 0.0);
    let p2 = GroundPoint::new(p3.x - outward.x, p3.y - outward.y);
    let mut pts = bezier(p0, p1, p2, p3, 24);
    pts.extend((1..=44).map(|i| arm_point(k, TRANSITION_AT + i as f64, o)));
    pts
}

fn arc_points(a0: f64, a1: f64) -> Vec<GroundPoint> {
    let n = ((a1 - a0) / 2f64.to_radians()).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| {
            let a = a0 + (a1 - a0) * i as f64 / n as f64;
            GroundPoint::new(RING_RADIUS * a.cos(), RING_RADIUS * a.sin())
        })
        .collect()
}

fn length_of(points: &[GroundPoint]) -> f64 {
    points.windows(2).map(|w| w[0].distance(w[1])).sum()
}

/// The route from arm `entry` to arm `exit` (`None` for a U-turn or an arm that does not exist).
pub fn route(entry: usize, exit: usize, scene: &Scene) -> Option<Route> {
    if entry >= ARMS || exit >= ARMS || entry == exit {
        return None;
    }
    let a0 = arm_angle(entry) + MERGE_ANGLE;
    let mut a1 = arm_angle(exit) - MERGE_ANGLE;
    while a1 <= a0 {
        a1 += TAU;
    }
    let (e, r, x) = (entry_points(entry), arc_points(a0, a1), exit_points(exit));
    let (le, lr, lx) = (length_of(&e), length_of(&r), length_of(&x));
    let mut pts = e;
    pts.extend(r.into_iter().skip(1));
    pts.extend(x.into_iter().skip(1));
    let path = Path::new(pts)?;
    let pieces = [
        Piece { segment: Segment::Entry(entry), from: 0.0, route_from: 0.0, len: le },
        Piece { segment: Segment::Ring, from: ring_coord(a0), route_from: le, len: lr },
        Piece { segment: Segment::Exit(exit), from: 0.0, route_from: le + lr, len: lx },
    ];
    // the yield line: where the entry first comes within YIELD_RADIUS of the centre
    let mut yield_s = le;
    let mut s = 0.0;
    while s < le {
        let p = path.pose(s).at;
        if p.x.hypot(p.y) <= YIELD_RADIUS {
            yield_s = s;
            break;
        }
        s += 0.1;
    }
    // crosswalks crossed, by sampling the lane every 0.1 m
    let mut crosswalks = Vec::new();
    for (arm, cw) in scene.crosswalks.iter().enumerate() {
        let mut span: Option<(f64, f64)> = None;
        let mut s = 0.0;
        while s <= path.length() {
            if cw.contains(path.pose(s).at) {
                span = Some(span.map_or((s, s), |(a, _)| (a, s)));
            }
            s += 0.1;
        }
        if let Some((a, b)) = span {
            crosswalks.push((arm, a, b));
        }
    }
    crosswalks.sort_by(|a, b| a.1.total_cmp(&b.1));
    Some(Route { entry, exit, path, pieces, yield_s, crosswalks })
}

/// Every route of the roundabout (12: each arm to each other arm), in (entry, exit) order.
pub fn routes(scene: &Scene) -> Vec<Route> {
    (0..ARMS).flat_map(|a| (0..ARMS).filter_map(move |b| route(a, b, scene))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_is_valid_and_routes_stay_on_the_road() {
        let s = scene();
        s.validate(std::path::Path::new("builtin")).unwrap();
        let rs = routes(&s);
        assert_eq!(rs.len(), 12);
        for r in &rs {
            let mut t = 0.25;
            while t <= r.path.length() - 0.25 {
                let p = r.path.pose(t).at;
                assert!(s.road[0].contains(p), "route {}→{} leaves the road at s = {t:.1}: {p:?}", r.entry, r.exit);
                t += 0.5;
            }
            assert_eq!(r.crosswalks.len(), 2, "each route crosses its entry's and its exit's crosswalk");
            assert!(r.yield_s > r.crosswalks[0].2 && r.yield_s < r.pieces[1].route_from);
            let total: f64 = r.pieces.iter().map(|p| p.len).sum();
            assert!((total - r.path.length()).abs() < 1e-9);
        }
        assert!(route(1, 1, &s).is_none() && route(0, 4, &s).is_none());
    }

    #[test]
    fn camera_sees_enough_landmarks() {
        let cam = camera();
        let lms = landmarks(&cam);
        assert!(lms.len() >= 16, "{} landmarks in view", lms.len());
        assert!((cam.centre().z - CAMERA_HEIGHT).abs() < 1e-9);
    }
}
