//! The metrics between data and simulation, computed from trajectory points alone (so a rollout
//! CSV written by [`super::protocol`] can be re-scored by any tool that reads the same columns).
//! The definitions (subjects, velocities, the paper's three JSDs, the WOSAC-style terms,
//! realism, rates) are `docs/behaviour-metrics.md`, included below.
#![doc = include_str!("../../../docs/behaviour-metrics.md")]

use super::kde::{jsd, jsd_bernoulli, Axis, Kde};
use crate::sim::collision::OrientedBox;
use crate::sim::world::SceneIndex;
use std::collections::BTreeMap;
use vibe_shared::TrajectoryPoint;

/// The scene bounds are padded by this much on every side for the occupancy grids, metres.
pub const PAD_M: f64 = 10.0;
/// The nearest-object distance when no other agent is nearer, metres.
pub const NEAREST_CAP_M: f64 = 50.0;
/// The time to collision when nothing closes in (WOSAC's cap), seconds.
pub const TTC_CAP_S: f64 = 5.0;

/// A metric's key, label for tables, whether lower is better, and its weight in `realism`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MetricInfo {
    /// Key in eval.json.
    pub key: &'static str,
    /// Column label in eval.md.
    pub label: &'static str,
    /// "lower" or "higher".
    pub better: &'static str,
    /// Weight in `realism` (0 when not part of it).
    pub weight: f64,
}

/// Raw WOSAC 2023 weights of the terms in `realism` (renormalised in [`REALISM_WEIGHTS`]).
const WOSAC: [(&str, f64); 7] = [
    ("jsd_speed", 0.05),
    ("jsd_accel", 0.05),
    ("jsd_yaw_rate", 0.05),
    ("jsd_nearest", 0.10),
    ("jsd_collision", 0.25),
    ("jsd_ttc", 0.10),
    ("jsd_offroad", 0.25),
];

/// The weights of `realism`: WOSAC's for the terms we have, summing to 1.
pub const REALISM_WEIGHTS: [(&str, f64); 7] = {
    let mut w = WOSAC;
    let total = 0.85;
    let mut i = 0;
    while i < w.len() {
        w[i].1 /= total;
        i += 1;
    }
    w
};

fn weight(key: &str) -> f64 {
    REALISM_WEIGHTS.iter().find(|(k, _)| *k == key).map_or(0.0, |w| w.1)
}

/// Every metric, in table order.
pub fn metric_infos() -> Vec<MetricInfo> {
    let m = |key, label, better| MetricInfo { key, label, better, weight: weight(key) };
    vec![
        m("jsd_speed", "JSD speed", "lower"),
        m("jsd_occupancy", "JSD occupancy", "lower"),
        m("jsd_joint", "JSD vel-occ", "lower"),
        m("jsd_accel", "JSD accel", "lower"),
        m("jsd_yaw_rate", "JSD yaw rate", "lower"),
        m("jsd_nearest", "JSD nearest dist", "lower"),
        m("jsd_ttc", "JSD TTC", "lower"),
        m("jsd_collision", "JSD collision", "lower"),
        m("jsd_offroad", "JSD off-road", "lower"),
        m("realism", "realism", "higher"),
        m("collision_rate", "coll. agents", "lower"),
        m("offroad_rate", "off-road", "lower"),
        m("goal_failure_rate", "goal fail", "lower"),
    ]
}

/// The fixed grids of every KDE, derived from the scene's bounds only.
#[derive(Debug, Clone, PartialEq)]
pub struct Grids {
    /// Speed.
    pub speed: [Axis; 1],
    /// (x, y).
    pub occupancy: [Axis; 2],
    /// (x, y, speed).
    pub joint: [Axis; 3],
    /// Acceleration.
    pub accel: [Axis; 1],
    /// Yaw rate.
    pub yaw_rate: [Axis; 1],
    /// Nearest-object distance.
    pub nearest: [Axis; 1],
    /// Time to collision.
    pub ttc: [Axis; 1],
}

impl Grids {
    /// The grids of a scene (see the module documentation for the values).
    pub fn of(scene: &SceneIndex) -> Self {
        let (lo, hi) = match scene.scene.bounds() {
            Some(b) => ((b.min.x - PAD_M, b.min.y - PAD_M), (b.max.x + PAD_M, b.max.y + PAD_M)),
            None => ((-100.0, -100.0), (100.0, 100.0)),
        };
        Self {
            speed: [Axis::over(0.0, 40.0, 0.1, 0.5)],
            occupancy: [Axis::over(lo.0, hi.0, 1.0, 1.5), Axis::over(lo.1, hi.1, 1.0, 1.5)],
            joint: [
                Axis::over(lo.0, hi.0, 2.0, 3.0),
                Axis::over(lo.1, hi.1, 2.0, 3.0),
                Axis::over(0.0, 40.0, 0.5, 1.0),
            ],
            accel: [Axis::over(-10.0, 10.0, 0.1, 0.3)],
            yaw_rate: [Axis::over(-3.0, 3.0, 0.02, 0.05)],
            nearest: [Axis::over(0.0, NEAREST_CAP_M, 0.25, 0.5)],
            ttc: [Axis::over(0.0, TTC_CAP_S, 0.05, 0.2)],
        }
    }
}

/// The samples of one window's vehicles.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Samples {
    /// Speeds, m/s.
    pub speed: Vec<f64>,
    /// (x, y) pairs.
    pub xy: Vec<f64>,
    /// (x, y, speed) triples.
    pub xys: Vec<f64>,
    /// Accelerations, m/s².
    pub accel: Vec<f64>,
    /// Yaw rates, rad/s.
    pub yaw_rate: Vec<f64>,
    /// Nearest-object distances, m.
    pub nearest: Vec<f64>,
    /// Times to collision, s.
    pub ttc: Vec<f64>,
    /// Vehicle steps overlapping another agent.
    pub collision_steps: usize,
    /// Vehicle steps off-road (beyond the drivable surface by more than the tolerance).
    pub offroad_steps: usize,
    /// Vehicle steps.
    pub steps: usize,
    /// Vehicle tracks.
    pub vehicles: usize,
    /// Vehicle tracks that overlap another agent at least once.
    pub vehicles_collided: usize,
    /// Vehicle tracks off the drivable surface at least once.
    pub vehicles_offroad: usize,
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

/// Velocities derived from positions, the same way for data and simulation (whatever the
/// velocity columns of the source hold): the velocity of a row is its displacement from the
/// previous frame of its track over `dt` (the track's first row keeps its recorded velocity).
/// Headings are kept as recorded (or as simulated): a box turned to a jittering displacement of
/// a queued car would overlap its neighbour where the recorded boxes do not.
fn kinematics(points: &[TrajectoryPoint], dt: f64) -> Vec<TrajectoryPoint> {
    let mut out = points.to_vec();
    let mut by_track: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, p) in points.iter().enumerate() {
        by_track.entry(p.track_id).or_default().push(i);
    }
    for rows in by_track.values_mut() {
        rows.sort_by_key(|&i| points[i].frame_id);
        for w in rows.windows(2) {
            let (a, b) = (&points[w[0]], &points[w[1]]);
            if b.frame_id != a.frame_id + 1 {
                continue;
            }
            let (dx, dy) = (b.x - a.x, b.y - a.y);
            let o = &mut out[w[1]];
            (o.vx, o.vy) = (dx / dt, dy / dt);
        }
    }
    out
}

/// The samples of a window's points (any order; `dt` seconds between frames). Velocities are
/// derived from the positions first (see the module documentation).
pub fn samples(points: &[TrajectoryPoint], scene: &SceneIndex, dt: f64) -> Samples {
    let points = &kinematics(points, dt)[..];
    let mut s = Samples::default();
    let mut by_frame: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    let mut by_track: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, p) in points.iter().enumerate() {
        by_frame.entry(p.frame_id).or_default().push(i);
        if p.agent_type.is_vehicle() {
            by_track.entry(p.track_id).or_default().push(i);
        }
    }
    let mut collided: BTreeMap<u32, bool> = BTreeMap::new();
    let mut offroad: BTreeMap<u32, bool> = BTreeMap::new();
    let mut boxes = Vec::new();
    for rows in by_frame.values() {
        boxes.clear();
        boxes.extend(rows.iter().map(|&i| OrientedBox::of(&points[i])));
        for (a, &i) in rows.iter().enumerate() {
            let p = &points[i];
            if !p.agent_type.is_vehicle() {
                continue;
            }
            let speed = p.vx.hypot(p.vy);
            s.speed.push(speed);
            s.xy.extend([p.x, p.y]);
            s.xys.extend([p.x, p.y, speed]);
            s.steps += 1;
            let (sn, cs) = p.psi_rad.sin_cos();
            let mut nearest = NEAREST_CAP_M;
            let mut ttc = TTC_CAP_S;
            let mut hit = false;
            for (b, &j) in rows.iter().enumerate() {
                if a == b {
                    continue;
                }
                let q = &points[j];
                let (dx, dy) = (q.x - p.x, q.y - p.y);
                nearest = nearest.min(dx.hypot(dy));
                if !hit && boxes[a].overlaps(&boxes[b], 0.0) {
                    hit = true;
                }
                // in the vehicle's frame: ahead along its heading, within the two half-widths
                let (lon, lat) = (cs * dx + sn * dy, -sn * dx + cs * dy);
                if lon > 0.0 && lat.abs() < 0.5 * (p.width + q.width) {
                    let closing = (p.vx - q.vx) * cs + (p.vy - q.vy) * sn;
                    let gap = (lon - 0.5 * (p.length + q.length)).max(0.0);
                    if closing > 1e-6 {
                        ttc = ttc.min(gap / closing);
                    }
                }
            }
            s.nearest.push(nearest);
            s.ttc.push(ttc);
            let off = scene.off_road(p.position_point());
            s.collision_steps += hit as usize;
            s.offroad_steps += off as usize;
            *collided.entry(p.track_id).or_default() |= hit;
            *offroad.entry(p.track_id).or_default() |= off;
        }
    }
    for rows in by_track.values_mut() {
        rows.sort_by_key(|&i| points[i].frame_id);
        for w in rows.windows(2) {
            let (a, b) = (&points[w[0]], &points[w[1]]);
            if b.frame_id != a.frame_id + 1 {
                continue;
            }
            s.accel.push((b.vx.hypot(b.vy) - a.vx.hypot(a.vy)) / dt);
            s.yaw_rate.push(wrap(b.psi_rad - a.psi_rad) / dt);
        }
    }
    s.vehicles = by_track.len();
    s.vehicles_collided = collided.values().filter(|&&c| c).count();
    s.vehicles_offroad = offroad.values().filter(|&&c| c).count();
    s
}

/// A point's centre as a ground point.
trait Position {
    fn position_point(&self) -> vibe_shared::GroundPoint;
}

impl Position for TrajectoryPoint {
    fn position_point(&self) -> vibe_shared::GroundPoint {
        vibe_shared::GroundPoint::new(self.x, self.y)
    }
}

fn rate(k: usize, n: usize) -> Option<f64> {
    (n > 0).then(|| k as f64 / n as f64)
}

/// Every metric between data samples `a` and simulated samples `b` (keys of
/// [`metric_infos`]; `goal_failure_rate` is left for the caller). The rates are `b`'s.
pub fn compare(a: &Samples, b: &Samples, g: &Grids) -> BTreeMap<String, Option<f64>> {
    let j = |axes: &[Axis], x: &[f64], y: &[f64]| Some(jsd(&Kde::new(axes, x).mass, &Kde::new(axes, y).mass));
    let mut m: BTreeMap<String, Option<f64>> = BTreeMap::new();
    m.insert("jsd_speed".into(), j(&g.speed, &a.speed, &b.speed));
    m.insert("jsd_occupancy".into(), j(&g.occupancy, &a.xy, &b.xy));
    m.insert("jsd_joint".into(), j(&g.joint, &a.xys, &b.xys));
    m.insert("jsd_accel".into(), j(&g.accel, &a.accel, &b.accel));
    m.insert("jsd_yaw_rate".into(), j(&g.yaw_rate, &a.yaw_rate, &b.yaw_rate));
    m.insert("jsd_nearest".into(), j(&g.nearest, &a.nearest, &b.nearest));
    m.insert("jsd_ttc".into(), j(&g.ttc, &a.ttc, &b.ttc));
    let bern = |ka: usize, kb: usize| match (rate(ka, a.steps), rate(kb, b.steps)) {
        (Some(p), Some(q)) => Some(jsd_bernoulli(p, q)),
        (None, None) => Some(0.0),
        _ => Some(1.0),
    };
    m.insert("jsd_collision".into(), bern(a.collision_steps, b.collision_steps));
    m.insert("jsd_offroad".into(), bern(a.offroad_steps, b.offroad_steps));
    let realism: f64 = REALISM_WEIGHTS.iter().map(|(k, w)| w * (1.0 - m[*k].unwrap_or(1.0))).sum();
    m.insert("realism".into(), Some(realism));
    m.insert("collision_rate".into(), rate(b.vehicles_collided, b.vehicles));
    m.insert("offroad_rate".into(), rate(b.vehicles_offroad, b.vehicles));
    m.insert("goal_failure_rate".into(), None);
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use vibe_shared::RoadUserClass;

    fn pt(id: u32, frame: u32, x: f64, y: f64, vx: f64) -> TrajectoryPoint {
        TrajectoryPoint {
            track_id: id,
            frame_id: frame,
            timestamp_ms: frame as i64 * 100,
            agent_type: RoadUserClass::Car,
            x,
            y,
            vx,
            vy: 0.0,
            psi_rad: 0.0,
            length: 4.0,
            width: 2.0,
        }
    }

    #[test]
    fn weights_sum_to_one_and_features_are_what_they_say() {
        let total: f64 = REALISM_WEIGHTS.iter().map(|w| w.1).sum();
        assert!((total - 1.0).abs() < 1e-12);
        let scene = SceneIndex::new(crate::synth::builtin::scene(), Default::default()).unwrap();
        // car 1 at 10 m/s closes on car 2 (2 m/s, 20 m ahead: bumper gap 16 m over 8 m/s = 2 s)
        // and on car 3 (stopped, 21 m ahead: 17 m over 10 m/s = 1.7 s), which overlaps car 2
        let pts = vec![
            pt(1, 0, -40.0, -1.75, 10.0),
            pt(1, 1, -38.9, -1.75, 11.0),
            pt(2, 0, -20.0, -1.75, 2.0),
            pt(3, 0, -19.0, -1.0, 0.0),
        ];
        let s = samples(&pts, &scene, 0.1);
        assert_eq!((s.steps, s.vehicles), (4, 3));
        assert!((s.ttc[0] - 1.7).abs() < 1e-9, "{:?}", s.ttc);
        assert!((s.accel[0] - 10.0).abs() < 1e-9);
        assert_eq!(s.vehicles_collided, 2);
        assert!((s.nearest[0] - 20.0f64.hypot(0.0)).abs() < 1e-9);
        let g = Grids::of(&scene);
        let m = compare(&s, &s, &g);
        assert!(m["jsd_joint"].unwrap().abs() < 1e-12);
        assert!((m["realism"].unwrap() - 1.0).abs() < 1e-12);
    }
}
