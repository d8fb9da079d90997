//! Route prototypes: the paths vehicles take through a scene, learnt from training trajectories,
//! so a policy knows the way to its exit (the observation's route waypoints, [`super::obs`]).
//!
//! The goal's distance and bearing alone do not say how to get there: in a roundabout the
//! bearing to an exit points across the island. A route is the centre line that recorded
//! vehicles drove from one entry to one exit. [`Routes::learn`] groups the training split's
//! vehicle tracks by (start, end): where a track ends is the exit it ends at, or — for a track
//! that ends at no exit, as where a camera's view ends before the mapped exits — a cluster of
//! recorded end points within the exit-matching distance of each other; where it starts is the
//! same for its first point. Per group it keeps
//! per group, the medoid track (the one nearest on average to the others, compared by
//! arc-length-normalised resampling), resampled every metre and smoothed. A medoid is a real
//! drive, so it stays on the road even where a group mixes lanes; a mean of two lanes would not.
//!
//! An agent taking control [`picks`](Routes::pick), of the routes to its goal (the routes ending
//! at its goal exit, or, for a point goal, the routes passing within the matching distance of
//! it ahead of the agent), the one that lies nearest to it and runs its way (distance plus a heading penalty), and
//! then follows its progress along
//! it ([`Routes::advance`]) within a window around the last progress, so that a route that
//! passes near itself cannot make the progress jump. An agent whose goal no training route
//! reaches has no route: its waypoints lie on the straight line to its goal (see
//! [`super::world::Env::observe`]).
//!
//! Routes are saved next to a policy (`routes.json` in the run folder, and in the sidecar) so
//! that evaluation and simulators compute the same observation as training did.

use super::path::{wrap_angle, Path};
use super::record::Recording;
use super::world::{Goal, SceneIndex};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use vibe_shared::GroundPoint;

/// Version of the routes file format.
pub const ROUTES_VERSION: u32 = 1;

/// A route's heading disagreement costs this many metres per radian when a route is picked.
const HEADING_COST_M: f64 = 4.0;
/// Tracks shorter than this (path length, metres) give no route.
const MIN_ROUTE_M: f64 = 5.0;
/// At most this many tracks of a group are compared for its medoid (evenly spread).
const MEDOID_TRACKS: usize = 48;
/// Progress looks this far back and ahead of the last progress each step, metres.
const PROGRESS_BACK_M: f64 = 3.0;
const PROGRESS_AHEAD_M: f64 = 15.0;

/// One route: where it starts and ends, how many tracks drove it, its centre line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Route {
    /// The exit id whose region the route starts at (`None`: it starts inside the scene).
    pub entry: Option<u32>,
    /// The exit id it ends at (`None`: it ends inside the scene, at its last point).
    pub exit: Option<u32>,
    /// Training tracks in its group.
    pub tracks: usize,
    /// The centre line, metres, one point per metre.
    pub points: Vec<[f64; 2]>,
}

/// The routes of a scene, as saved in `routes.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoutesFile {
    /// [`ROUTES_VERSION`].
    pub version: u32,
    /// A point goal is reached by the routes passing within this distance of it, metres.
    pub match_m: f64,
    /// The routes.
    pub routes: Vec<Route>,
}

/// The routes of a scene with their arc-length paths.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Routes {
    routes: Vec<Route>,
    paths: Vec<Path>,
    match_m: f64,
}

/// Where an agent is on its route.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteProgress {
    /// Index of the route.
    pub route: usize,
    /// Arc length of the agent's projection on it, metres.
    pub s: f64,
}

impl Routes {
    /// No routes (every agent's waypoints lie on the straight line to its goal).
    pub fn none() -> Self {
        Self::default()
    }

    /// Routes from a file's contents; routes with fewer than two distinct finite points are
    /// refused with their index.
    pub fn from_file(file: RoutesFile) -> Result<Self, String> {
        if file.version != ROUTES_VERSION {
            return Err(format!("routes version {} (this build reads {ROUTES_VERSION})", file.version));
        }
        let mut paths = Vec::with_capacity(file.routes.len());
        for (i, r) in file.routes.iter().enumerate() {
            let pts = r.points.iter().map(|p| GroundPoint::new(p[0], p[1])).collect();
            paths.push(Path::new(pts).ok_or_else(|| format!("route {i}: fewer than two distinct finite points"))?);
        }
        if !(file.match_m.is_finite() && file.match_m >= 0.0) {
            return Err(format!("match_m {} is not a distance", file.match_m));
        }
        Ok(Self { routes: file.routes, paths, match_m: file.match_m })
    }

    /// The file form.
    pub fn to_file(&self) -> RoutesFile {
        RoutesFile { version: ROUTES_VERSION, match_m: self.match_m, routes: self.routes.clone() }
    }

    /// Read `routes.json`; errors name the file.
    pub fn read(path: &std::path::Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let file: RoutesFile =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: not a routes file: {e}", path.display()))?;
        Self::from_file(file).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    /// The routes of a run folder for its layout: none for a layout without route waypoints,
    /// else `routes.json` (an error naming it when it is missing or bad).
    pub fn of_run(dir: &std::path::Path, layout: &super::obs::ObsLayout) -> anyhow::Result<Self> {
        if layout.route_ahead_m.is_empty() {
            return Ok(Self::none());
        }
        Self::read(&dir.join("routes.json"))
    }

    /// Write `routes.json` (atomically).
    pub fn write(&self, path: &std::path::Path) -> anyhow::Result<()> {
        let text = serde_json::to_string(&self.to_file())?;
        Ok(vibe_shared::output::write_atomic(path, text.as_bytes())?)
    }

    /// The routes.
    pub fn routes(&self) -> &[Route] {
        &self.routes
    }

    /// Number of routes.
    pub fn len(&self) -> usize {
        self.routes.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.routes.is_empty()
    }

    /// The path of route `k`.
    pub fn path(&self, k: usize) -> &Path {
        &self.paths[k]
    }

    /// Learn the routes of `rec`'s vehicle tracks in `scene` (see the module documentation).
    /// A track's end is the exit within `exit_match_m` of its last position, else the cluster
    /// of end points (each within `exit_match_m` of the cluster's first) it falls in; its start
    /// likewise for its first position.
    pub fn learn(scene: &SceneIndex, rec: &Recording, exit_match_m: f64) -> Self {
        let exit_ids = scene.exit_ids();
        // where a track starts or ends: an exit id, or a cluster of points away from exits
        #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
        enum Place {
            Exit(u32),
            Cluster(usize),
        }
        let mut centres: Vec<GroundPoint> = Vec::new();
        let mut place = |p: GroundPoint| match scene.goal_of(p, exit_match_m) {
            Goal::Exit(e) => Place::Exit(exit_ids[e]),
            Goal::Point(_) => Place::Cluster(match centres.iter().position(|c| c.distance(p) <= exit_match_m) {
                Some(c) => c,
                None => {
                    centres.push(p);
                    centres.len() - 1
                }
            }),
        };
        let mut groups: BTreeMap<(Place, Place), Vec<Path>> = BTreeMap::new();
        for t in rec.tracks.iter().filter(|t| t.class.is_vehicle() && t.states.len() >= 2) {
            let Some(path) = Path::new(t.states.iter().map(|s| s.position()).collect()) else { continue };
            if path.length() < MIN_ROUTE_M {
                continue;
            }
            let (first, last) = (t.states[0].position(), t.states[t.states.len() - 1].position());
            let key = (place(first), place(last));
            groups.entry(key).or_default().push(path);
        }
        let exit_of = |p: Place| match p {
            Place::Exit(id) => Some(id),
            Place::Cluster(_) => None,
        };
        let mut routes = Vec::new();
        let mut paths = Vec::new();
        for ((start, end), members) in groups {
            let (entry, exit) = (exit_of(start), exit_of(end));
            let step = members.len().div_ceil(MEDOID_TRACKS).max(1);
            let sampled: Vec<&Path> = members.iter().step_by(step).collect();
            let shapes: Vec<Vec<GroundPoint>> = sampled.iter().map(|p| normalised(p, 24)).collect();
            let best = (0..shapes.len())
                .min_by(|&a, &b| {
                    let cost = |i: usize| shapes.iter().map(|o| mean_distance(&shapes[i], o)).sum::<f64>();
                    cost(a).total_cmp(&cost(b))
                })
                .expect("groups are non-empty");
            let line = smoothed(&every_metre(sampled[best]), 2);
            let Some(path) = Path::new(line.clone()) else { continue };
            routes.push(Route {
                entry,
                exit,
                tracks: members.len(),
                points: line.iter().map(|p| [p.x, p.y]).collect(),
            });
            paths.push(path);
        }
        Self { routes, paths, match_m: exit_match_m }
    }

    /// The route an agent at `p` heading `psi` follows to its goal (the exit `exit_id`, or with
    /// `None` the point `goal`): of the routes ending at that exit, or passing within the
    /// matching distance of the point ahead of the agent, the one nearest to the agent (distance plus
    /// `HEADING_COST_M` per radian of heading disagreement), with the agent's progress on it.
    /// `None` when no route reaches the goal.
    pub fn pick(&self, exit_id: Option<u32>, goal: GroundPoint, p: GroundPoint, psi: f64) -> Option<RouteProgress> {
        let mut best: Option<(f64, RouteProgress)> = None;
        for (k, r) in self.routes.iter().enumerate() {
            let path = &self.paths[k];
            let (s, d) = path.project(p);
            let reaches = match exit_id {
                Some(id) => r.exit == Some(id),
                None => {
                    // a point goal (where a recording stopped): a route passing it ahead
                    let (sg, dg) = path.project(goal);
                    dg <= self.match_m && sg >= s - 1.0
                }
            };
            if !reaches {
                continue;
            }
            let cost = d + HEADING_COST_M * wrap_angle(path.pose(s).heading - psi).abs();
            if best.is_none_or(|(c, _)| cost < c) {
                best = Some((cost, RouteProgress { route: k, s }));
            }
        }
        best.map(|(_, r)| r)
    }

    /// The progress after the agent moved to `p`: its projection on the route within a window
    /// around the last progress (never more than `PROGRESS_BACK_M` back).
    pub fn advance(&self, at: RouteProgress, p: GroundPoint) -> RouteProgress {
        let path = &self.paths[at.route];
        let s = path.project_within(p, at.s - PROGRESS_BACK_M, at.s + PROGRESS_AHEAD_M);
        RouteProgress { route: at.route, s }
    }

    /// The point `ahead` metres past the progress along the route, continued straight along
    /// its last heading beyond its end.
    pub fn ahead(&self, at: RouteProgress, ahead: f64) -> GroundPoint {
        let path = &self.paths[at.route];
        let s = at.s + ahead;
        let len = path.length();
        if s <= len {
            return path.pose(s).at;
        }
        let end = path.pose(len);
        let (sn, cs) = end.heading.sin_cos();
        GroundPoint::new(end.at.x + cs * (s - len), end.at.y + sn * (s - len))
    }
}

/// `n` points at equal fractions of the path's length.
fn normalised(p: &Path, n: usize) -> Vec<GroundPoint> {
    (0..n).map(|i| p.pose(p.length() * i as f64 / (n - 1) as f64).at).collect()
}

fn mean_distance(a: &[GroundPoint], b: &[GroundPoint]) -> f64 {
    a.iter().zip(b).map(|(p, q)| p.distance(*q)).sum::<f64>() / a.len().max(1) as f64
}

/// The path resampled every metre (the end point included).
fn every_metre(p: &Path) -> Vec<GroundPoint> {
    let n = p.length().floor() as usize;
    let mut out: Vec<GroundPoint> = (0..=n).map(|i| p.pose(i as f64).at).collect();
    let end = p.pose(p.length()).at;
    if out.last().is_none_or(|q| q.distance(end) > 1e-6) {
        out.push(end);
    }
    out
}

/// A moving average over `±half` points, the two ends kept (recorded tracks jitter).
fn smoothed(pts: &[GroundPoint], half: usize) -> Vec<GroundPoint> {
    let n = pts.len();
    (0..n)
        .map(|i| {
            let h = half.min(i).min(n - 1 - i);
            let w = &pts[i - h..=i + h];
            let k = w.len() as f64;
            GroundPoint::new(w.iter().map(|p| p.x).sum::<f64>() / k, w.iter().map(|p| p.y).sum::<f64>() / k)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_moves_forward_and_waypoints_continue_past_the_end() {
        let file = RoutesFile {
            version: ROUTES_VERSION,
            match_m: 3.0,
            routes: vec![Route {
                entry: Some(1),
                exit: Some(2),
                tracks: 3,
                points: (0..=10).map(|i| [i as f64, 0.0]).collect(),
            }],
        };
        let r = Routes::from_file(file).unwrap();
        let o = GroundPoint::new(0.0, 0.0);
        assert!(r.pick(Some(3), o, o, 0.0).is_none(), "no route to exit 3");
        assert!(r.pick(None, GroundPoint::new(20.0, 0.0), o, 0.0).is_none(), "no route passes near that point");
        let near = r.pick(None, GroundPoint::new(12.0, 1.0), o, 0.0).unwrap();
        assert_eq!(near.route, 0, "a route passing within 3 m of a point goal reaches it");
        let beside = r.pick(None, GroundPoint::new(5.0, 2.0), o, 0.0).unwrap();
        assert_eq!(beside.route, 0, "also in its middle");
        assert!(r.pick(None, GroundPoint::new(1.0, 0.0), GroundPoint::new(6.0, 0.0), 0.0).is_none(), "not behind");
        let at = r.pick(Some(2), o, GroundPoint::new(2.0, 1.0), 0.0).unwrap();
        assert!((at.s - 2.0).abs() < 1e-12);
        let at = r.advance(at, GroundPoint::new(4.5, -0.5));
        assert!((at.s - 4.5).abs() < 1e-12);
        // a jump far back is held to the window
        let back = r.advance(at, GroundPoint::new(0.0, 0.0));
        assert!((back.s - 1.5).abs() < 1e-12, "{back:?}");
        assert_eq!(r.ahead(at, 2.0), GroundPoint::new(6.5, 0.0));
        let past = r.ahead(at, 10.0);
        assert!((past.x - 14.5).abs() < 1e-9 && past.y.abs() < 1e-9, "{past:?}");
    }

    #[test]
    fn bad_files_are_refused() {
        let file = RoutesFile {
            version: ROUTES_VERSION,
            match_m: 8.0,
            routes: vec![Route { entry: None, exit: Some(1), tracks: 1, points: vec![[0.0, 0.0], [f64::NAN, 1.0]] }],
        };
        assert!(Routes::from_file(file).unwrap_err().contains("route 0"));
        let file = RoutesFile { version: 99, match_m: 8.0, routes: vec![] };
        assert!(Routes::from_file(file).is_err());
    }

    #[test]
    fn smoothing_keeps_ends_and_straight_lines() {
        let pts: Vec<GroundPoint> = (0..6).map(|i| GroundPoint::new(i as f64, 0.0)).collect();
        assert_eq!(smoothed(&pts, 2), pts);
    }
}
