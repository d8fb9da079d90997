//! The simulator core: one scene, one recording, and the agents under policy control.
//!
//! An [`Env`] is reset to any frame of a [`Recording`] with every agent at its recorded state.
//! Each [`step`](Env::step) advances one frame interval: agents under control move by their
//! `(forward, left)` displacement actions under [`SimConfig::motion`] (see [`super::obs::Motion`]:
//! by default to the displaced point with the heading along the displacement; optionally along a
//! curvature-limited arc, so a car neither slides sideways nor spins on the spot); every
//! other agent is played back from the recording, entering and leaving as recorded. After the
//! move each controlled agent is checked for collisions (its box against every other agent's, its
//! centre against the drivable surface for vehicles), for reaching its goal (the exit region of
//! its recorded last state, or that state itself when it is not near an exit) and for the end of
//! its recording; then it is scanned by the pseudo-LiDAR.
//!
//! Real data is simulated as recorded: a vehicle is off-road only when its centre is more than
//! [`SceneIndex::offroad_tolerance_m`] beyond the drivable surface (real drivers queue a metre
//! beside their lanelet), and one that starts there is simulated from there (and counted). The
//! goal region and goal matching agree: a track whose recorded end is up to
//! [`SimConfig::exit_match_m`] from its exit reaches that exit within that distance, so a replay
//! of the data reaches every goal.
//!
//! A controlled agent leaves the scene when it reaches its goal or its recording ends (it
//! entered and leaves as recorded); a collision is reported and, with
//! [`SimConfig::end_on_collision`], also ends it. [`Control::Vehicles`] puts every vehicle
//! present now or entering later under control (evaluation, PS-GAIL), up to the slot count.
//!
//! [`Env::step_replay`] moves every controlled agent to its recorded next state (heading and
//! velocity too): the expert baseline scores exactly as the data.
//!
//! Observations carry the waypoints of each controlled agent's route to its goal
//! ([`super::routes`], set with [`Env::set_routes`]); its route is picked when it takes control
//! and its progress along it follows every step.
//!
//! After [`Env::new`] and the first reset nothing in `step` or `observe` allocates.

use super::grid::EdgeGrid;
use super::lidar::{Lidar, LidarConfig, ScanBuffer};
use super::obs::{Motion, ObsLayout};
use super::record::{Recording, State};
use super::routes::{RouteProgress, Routes};
use std::sync::Arc;
use vibe_shared::formats::scene::{ExitGeometry, Scene};
use vibe_shared::GroundPoint;

mod agent;
pub mod open;

pub use agent::{Crowd, Driver, Sensed};

/// Displacement below which the heading is kept rather than taken from the step, metres.
pub const MOVE_EPS: f64 = 0.05;

/// Settings of the simulator core.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// The LiDAR beam pattern.
    pub lidar: LidarConfig,
    /// Scans stacked in an observation.
    pub stack: usize,
    /// A recorded last state within this distance of an exit makes that exit the goal, metres.
    pub exit_match_m: f64,
    /// The goal is reached within this distance of the goal region, metres, or within the
    /// distance of the recorded end from it when that is larger (so that matching and reaching
    /// agree: see [`SceneIndex::goal_and_reach`]).
    pub goal_radius_m: f64,
    /// Whether a collision ends the agent's episode (training) or is only counted (evaluation).
    pub end_on_collision: bool,
    /// Whether reaching the goal ends the agent's episode (training) or the agent goes on as
    /// recorded until its recording ends (evaluation).
    pub release_at_goal: bool,
    /// Whether observations carry the route waypoints ([`super::obs::ROUTE_AHEAD_M`]).
    pub route: bool,
    /// The motion model of the actions.
    pub motion: Motion,
    /// Whether observations end with the agent's pace ([`super::record::TrackRecord::pace`]).
    pub pace: bool,
    /// Whether observations end with what stands on the route ahead ([`super::ahead`]).
    pub path: bool,
    /// With the path ahead: the rule of priority among vehicles ([`ObsLayout::path_priority`]).
    pub path_priority: bool,
    /// With the path ahead: the policy's forward step is limited by [`crate::shield`].
    pub shield: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            lidar: LidarConfig::default(),
            stack: 4,
            exit_match_m: 8.0,
            goal_radius_m: 3.0,
            end_on_collision: true,
            release_at_goal: true,
            route: true,
            motion: Motion::Chord,
            pace: true,
            path: true,
            path_priority: true,
            shield: true,
        }
    }
}

/// Why a window file could not be read as a recording.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WindowError {
    /// Unreadable or malformed trajectory CSV (names the file, line and field).
    #[error(transparent)]
    Format(#[from] vibe_shared::FormatError),
    /// Rows that do not make a recording (names the file, track and frame).
    #[error("{}: {error}", path.display())]
    Recording {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        error: super::record::RecordingError,
    },
}

impl SceneIndex {
    /// Read a window (trajectory CSV) as the evaluation reads it: every row, the default limits,
    /// and the vehicles that start off-road counted against this scene.
    pub fn read_window(&self, path: &std::path::Path) -> Result<Recording, WindowError> {
        let table = vibe_shared::formats::trajectory::read_trajectories(path)?;
        let points: Vec<_> = table.points().copied().collect();
        Recording::with_checks(&points, Default::default(), Some((&self.grid, self.offroad_tolerance_m)))
            .map_err(|error| WindowError::Recording { path: path.to_path_buf(), error })
    }
}

impl SimConfig {
    /// The evaluation's settings for an exported policy's `layout` and `rules` (its sidecar):
    /// collisions are counted, not ending an episode; an agent leaves at its goal.
    pub fn of_policy(layout: &ObsLayout, rules: &super::obs::SimRules) -> Self {
        Self {
            lidar: layout.lidar,
            stack: layout.stack,
            exit_match_m: rules.exit_match_m,
            goal_radius_m: rules.goal_radius_m,
            end_on_collision: false,
            release_at_goal: true,
            route: !layout.route_ahead_m.is_empty(),
            motion: layout.motion,
            pace: layout.pace,
            path: layout.path,
            path_priority: layout.path_priority,
            shield: layout.shield,
        }
    }
}

/// The default off-road tolerance: a vehicle's centre may be this far beyond the drivable
/// surface before it counts as off-road, metres.
pub const DEFAULT_OFFROAD_TOLERANCE_M: f64 = 1.0;

/// The static scene indexed for the simulator (shared by every environment).
#[derive(Debug)]
pub struct SceneIndex {
    /// The scene.
    pub scene: Scene,
    /// Its pseudo-LiDAR index.
    pub lidar: Lidar,
    /// Its edge grid (point-in-road tests).
    pub grid: EdgeGrid,
    /// Exit indices sorted by id (the one-hot order): `exit_order[k]` indexes `scene.exits`.
    exit_order: Vec<usize>,
    /// A vehicle's centre counts as off-road only this far beyond the drivable surface, metres.
    pub offroad_tolerance_m: f64,
}

impl SceneIndex {
    /// Index a scene; `None` when it has no finite bounds or the LiDAR config is invalid.
    pub fn new(scene: Scene, lidar: LidarConfig) -> Option<Self> {
        let grid = EdgeGrid::new(&scene, 2.0)?;
        let lidar = Lidar::new(&scene, lidar)?;
        let mut exit_order: Vec<usize> = (0..scene.exits.len()).collect();
        exit_order.sort_by_key(|&i| scene.exits[i].id);
        Some(Self { scene, lidar, grid, exit_order, offroad_tolerance_m: DEFAULT_OFFROAD_TOLERANCE_M })
    }

    /// The same index with another off-road tolerance, metres (negative or NaN: zero).
    pub fn with_offroad_tolerance(mut self, metres: f64) -> Self {
        self.offroad_tolerance_m = if metres >= 0.0 { metres } else { 0.0 };
        self
    }

    /// Whether a vehicle centred at `p` is off-road: beyond the drivable surface by more than the
    /// tolerance (the one off-road rule of the simulator, the metrics and `prepare`).
    pub fn off_road(&self, p: GroundPoint) -> bool {
        self.grid.off_road(p, self.offroad_tolerance_m)
    }

    /// The id of one-hot exit `k`.
    pub fn exit_id(&self, k: usize) -> u32 {
        self.scene.exits[self.exit_order[k]].id
    }

    /// The exit ids in one-hot order.
    pub fn exit_ids(&self) -> Vec<u32> {
        self.exit_order.iter().map(|&i| self.scene.exits[i].id).collect()
    }

    /// The nearest point of one-hot exit `k` to `p`.
    fn exit_nearest(&self, k: usize, p: GroundPoint) -> GroundPoint {
        match &self.scene.exits[self.exit_order[k]].geometry {
            ExitGeometry::Line(pts) => nearest_on_polyline(pts, p, false),
            ExitGeometry::Area(poly) if poly.contains(p) => p,
            ExitGeometry::Area(poly) => nearest_on_polyline(&poly.exterior, p, true),
        }
    }

    /// The goal of a track that ends at `last`: the nearest exit within `match_m`, else the
    /// point itself.
    pub fn goal_of(&self, last: GroundPoint, match_m: f64) -> Goal {
        (0..self.exit_order.len())
            .map(|k| (k, self.exit_nearest(k, last).distance(last)))
            .filter(|&(_, d)| d <= match_m)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(Goal::Point(last), |(k, _)| Goal::Exit(k))
    }

    /// The goal of a track that ends at `last` and the distance within which it is reached: the
    /// goal radius, or the recorded end's own distance from the goal region when larger (an end
    /// matched to an exit 8 m away reaches it at 8 m), so that the recorded end always reaches it.
    pub fn goal_and_reach(&self, last: GroundPoint, cfg: &SimConfig) -> (Goal, f64) {
        let goal = self.goal_of(last, cfg.exit_match_m);
        let d = self.goal_nearest(goal, last).distance(last);
        (goal, cfg.goal_radius_m.max(d))
    }

    /// Whether `p` is within `reach_m` of `goal`'s region (the goal test of every step).
    pub fn within_reach(&self, goal: Goal, p: GroundPoint, reach_m: f64) -> bool {
        self.goal_nearest(goal, p).distance(p) <= reach_m
    }

    /// The nearest point of the goal region to `p`.
    pub fn goal_nearest(&self, goal: Goal, p: GroundPoint) -> GroundPoint {
        match goal {
            Goal::Exit(k) => self.exit_nearest(k, p),
            Goal::Point(q) => q,
        }
    }
}

fn nearest_on_polyline(pts: &[GroundPoint], p: GroundPoint, closed: bool) -> GroundPoint {
    let n = pts.len();
    let segments = if closed { n } else { n.saturating_sub(1) };
    let mut best = (f64::INFINITY, pts.first().copied().unwrap_or(p));
    for i in 0..segments {
        let q = super::lidar::nearest_on_segment(p, pts[i], pts[(i + 1) % n]);
        let d = q.distance(p);
        if d < best.0 {
            best = (d, q);
        }
    }
    best.1
}

/// Where a controlled agent is going.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Goal {
    /// One-hot exit index (exits sorted by id).
    Exit(usize),
    /// The recorded end point (not near any exit).
    Point(GroundPoint),
}

/// Which agents a reset puts under control.
#[derive(Debug, Clone, PartialEq)]
pub enum Control {
    /// These track ids (each must be present at the reset frame).
    Tracks(Vec<u32>),
    /// Every vehicle present at the reset frame or entering later, while slots are free.
    Vehicles,
}

/// What happened to one controlled slot in one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepInfo {
    /// The slot holds an agent (after the step, or it was just released by this step).
    pub occupied: bool,
    /// The agent entered control in this step (its observation starts a new episode).
    pub entered: bool,
    /// Its box overlaps another agent's.
    pub collided_agent: bool,
    /// It (a vehicle) is off-road: beyond the drivable surface by more than the tolerance.
    pub offroad: bool,
    /// It reached its goal.
    pub goal: bool,
    /// Its recording ended before it reached the goal.
    pub timeout: bool,
    /// The episode of this slot ended in this step (the slot is free afterwards).
    pub done: bool,
}

/// An error of a reset or step, naming the agent and frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A reset frame outside the recording.
    #[error("frame {frame} is outside the recording (frames {first}..={last})")]
    Frame {
        /// Asked frame.
        frame: u32,
        /// First frame.
        first: u32,
        /// Last frame.
        last: u32,
    },
    /// A track asked for control that is not present at the frame.
    #[error("track {track} is not present at frame {frame}")]
    Absent {
        /// Track id.
        track: u32,
        /// Frame.
        frame: u32,
    },
    /// More agents asked for than slots.
    #[error("{asked} agents asked for control at frame {frame}, but the environment has {slots} slots")]
    Slots {
        /// Asked.
        asked: usize,
        /// Slots.
        slots: usize,
        /// Frame.
        frame: u32,
    },
    /// A non-finite action.
    #[error("track {track} frame {frame}: action ({dx}, {dy}) is not finite")]
    Action {
        /// Track id.
        track: u32,
        /// Frame.
        frame: u32,
        /// Forward.
        dx: f64,
        /// Left.
        dy: f64,
    },
}

#[derive(Debug, Clone)]
struct Slot {
    /// Track index in the recording.
    track: usize,
    /// The agent: state, goal, route, pace, scans.
    driver: Driver,
    active: bool,
    /// Took control in this step; its history is filled once the present agents are known.
    fresh: bool,
    /// Released in this step (not reusable until the next).
    released: bool,
}

/// One simulated environment.
#[derive(Debug, Clone)]
pub struct Env {
    scene: Arc<SceneIndex>,
    rec: Arc<Recording>,
    cfg: SimConfig,
    layout: ObsLayout,
    frame: u32,
    control_vehicles: bool,
    slots: Vec<Slot>,
    /// The agents present now, and for each (track index, controlling slot or `FREE`).
    crowd: Crowd,
    present: Vec<(usize, usize)>,
    /// Scratch for scans of past frames (history fill).
    past: Crowd,
    /// `left[track] == epoch`: the track was controlled in this episode and has left.
    left: Vec<u32>,
    epoch: u32,
    scan_buf: ScanBuffer,
    routes: Arc<Routes>,
    /// Vehicles that wanted a slot but found none (counted; they are played back instead).
    pub overflow: u64,
}

const FREE: usize = usize::MAX;

impl Env {
    /// An environment with `slots` controlled-agent slots over a scene and recording.
    pub fn new(scene: Arc<SceneIndex>, rec: Arc<Recording>, cfg: SimConfig, slots: usize) -> Self {
        let cfg = SimConfig { stack: cfg.stack.max(1), ..cfg };
        let route_ahead_m = if cfg.route { super::obs::ROUTE_AHEAD_M.to_vec() } else { Vec::new() };
        let layout = ObsLayout {
            lidar: cfg.lidar,
            stack: cfg.stack,
            exit_ids: scene.exit_ids(),
            dt: rec.dt,
            route_ahead_m,
            motion: cfg.motion,
            pace: cfg.pace,
            pace_default_mps: cfg.pace.then(|| median_pace(&rec)).flatten(),
            path: cfg.path,
            path_priority: cfg.path && cfg.path_priority,
            shield: cfg.path && cfg.shield,
        };
        let most = (rec.first_frame..=rec.last_frame()).map(|f| rec.active(f).len()).max().unwrap_or(0);
        let slot = Slot { track: 0, driver: Driver::new(&layout), active: false, fresh: false, released: false };
        Self {
            scan_buf: ScanBuffer::new(&cfg.lidar),
            crowd: Crowd::with_capacity(most),
            present: Vec::with_capacity(most),
            past: Crowd::with_capacity(most),
            left: vec![0; rec.tracks.len()],
            epoch: 0,
            slots: vec![slot; slots],
            routes: Arc::new(Routes::none()),
            layout,
            scene,
            rec,
            cfg,
            frame: 0,
            control_vehicles: false,
            overflow: 0,
        }
    }

    /// Use `routes` for the route waypoints (learnt from the training split: [`Routes::learn`]);
    /// agents under control now pick their route again. Without routes every agent's waypoints
    /// lie on the straight line to its goal.
    pub fn set_routes(&mut self, routes: Arc<Routes>) {
        self.routes = routes;
        for s in self.slots.iter_mut().filter(|s| s.active) {
            s.driver.route = s.driver.pick_route(&self.scene, &self.routes);
        }
    }

    /// The routes in use.
    pub fn routes(&self) -> &Arc<Routes> {
        &self.routes
    }

    /// The route progress of an occupied slot (`None` also when it has no route).
    pub fn slot_route(&self, slot: usize) -> Option<RouteProgress> {
        self.slots.get(slot).filter(|s| s.active).and_then(|s| s.driver.route)
    }

    /// The observation layout.
    pub fn layout(&self) -> &ObsLayout {
        &self.layout
    }

    /// The settings.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The recording played back.
    pub fn recording(&self) -> &Arc<Recording> {
        &self.rec
    }

    /// The scene.
    pub fn scene(&self) -> &Arc<SceneIndex> {
        &self.scene
    }

    /// The current frame.
    pub fn frame(&self) -> u32 {
        self.frame
    }

    /// Number of slots.
    pub fn slots(&self) -> usize {
        self.slots.len()
    }

    /// The track index (into the recording) of an occupied slot.
    pub fn slot_track(&self, slot: usize) -> Option<usize> {
        self.slots.get(slot).filter(|s| s.active).map(|s| s.track)
    }

    /// The simulated state of an occupied slot.
    pub fn slot_state(&self, slot: usize) -> Option<State> {
        self.slots.get(slot).filter(|s| s.active).map(|s| s.driver.state)
    }

    /// The goal of an occupied slot.
    pub fn slot_goal(&self, slot: usize) -> Option<Goal> {
        self.slots.get(slot).filter(|s| s.active).map(|s| s.driver.goal)
    }

    /// The goal of an occupied slot and the distance of its region within which it is reached.
    pub fn slot_goal_reach(&self, slot: usize) -> Option<(Goal, f64)> {
        self.slots.get(slot).filter(|s| s.active).map(|s| (s.driver.goal, s.driver.reach_m))
    }

    /// The pace an occupied slot's observation carries, m/s.
    pub fn slot_pace(&self, slot: usize) -> Option<f64> {
        self.slots.get(slot).filter(|s| s.active).map(|s| s.driver.pace)
    }

    /// Whether the agent in slot `k` is within reach of its goal now.
    pub fn slot_at_goal(&self, k: usize) -> bool {
        self.slots.get(k).filter(|s| s.active).is_some_and(|s| {
            let d = &s.driver;
            self.scene.within_reach(d.goal, d.state.position(), d.reach_m)
        })
    }

    /// Number of occupied slots.
    pub fn occupied(&self) -> usize {
        self.slots.iter().filter(|s| s.active).count()
    }

    /// Every agent present now: (track index, state, controlling slot); controlled agents at
    /// their simulated state.
    pub fn agents(&self) -> impl Iterator<Item = (usize, State, Option<usize>)> + '_ {
        self.present.iter().map(move |&(track, slot)| {
            if slot == FREE {
                (track, *self.rec.tracks[track].at(self.frame).expect("present"), None)
            } else {
                (track, self.slots[slot].driver.state, Some(slot))
            }
        })
    }

    /// Write the observation of slot `k` into `out` (`layout().len()` values). An empty slot
    /// gives zeros.
    pub fn observe(&self, k: usize, out: &mut [f32]) {
        match self.slots.get(k).filter(|s| s.active) {
            Some(s) => s.driver.observe(&self.crowd, &self.scene, &self.routes, &self.layout, out),
            None => out.iter_mut().for_each(|v| *v = 0.0),
        }
    }

    /// Reset to `frame` with every agent at its recorded state and `control` under control.
    pub fn reset(&mut self, frame: u32, control: &Control) -> Result<(), SimError> {
        let (first, last) = (self.rec.first_frame, self.rec.last_frame());
        if frame < first || frame > last {
            return Err(SimError::Frame { frame, first, last });
        }
        let mut wanted = Vec::new();
        if let Control::Tracks(ids) = control {
            if ids.len() > self.slots.len() {
                return Err(SimError::Slots { asked: ids.len(), slots: self.slots.len(), frame });
            }
            wanted.reserve(ids.len());
            for &id in ids {
                let t = self.rec.track_index(id).filter(|&t| self.rec.tracks[t].at(frame).is_some());
                wanted.push(t.ok_or(SimError::Absent { track: id, frame })?);
            }
        }
        self.frame = frame;
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.left.iter_mut().for_each(|l| *l = 0);
            self.epoch = 1;
        }
        self.slots.iter_mut().for_each(|s| (s.active, s.fresh, s.released) = (false, false, false));
        self.control_vehicles = matches!(control, Control::Vehicles);
        for (k, &t) in wanted.iter().enumerate() {
            self.occupy(k, t);
        }
        self.rebuild_present(true);
        self.fill_fresh(None);
        Ok(())
    }

    fn occupy(&mut self, k: usize, track: usize) {
        let t = &self.rec.tracks[track];
        let last = *t.states.last().expect("tracks have states");
        let (goal, reach_m) = self.scene.goal_and_reach(last.position(), &self.cfg);
        let s = &mut self.slots[k];
        s.track = track;
        let d = &mut s.driver;
        d.state = *t.at(self.frame).expect("present");
        (d.class, d.length, d.width) = (t.class, t.length, t.width);
        d.goal = goal;
        d.reach_m = reach_m;
        d.pace = t.pace(self.frame, self.rec.dt);
        s.active = true;
        s.fresh = true;
        s.driver.route = s.driver.pick_route(&self.scene, &self.routes);
    }

    fn release(&mut self, k: usize) {
        let s = &mut self.slots[k];
        s.active = false;
        s.released = true;
        self.left[s.track] = self.epoch;
    }

    /// Rebuild the agents present at `self.frame`; controlled slots keep their simulated state.
    /// With [`Control::Vehicles`], vehicles entering now (or present at a reset) take free slots.
    fn rebuild_present(&mut self, at_reset: bool) {
        self.present.clear();
        self.crowd.clear();
        let rec = Arc::clone(&self.rec);
        for &i in rec.active(self.frame) {
            let i = i as usize;
            if self.left[i] == self.epoch {
                continue;
            }
            let t = &rec.tracks[i];
            let mut slot = self.slots.iter().position(|s| s.active && s.track == i).unwrap_or(FREE);
            if slot == FREE
                && self.control_vehicles
                && t.class.is_vehicle()
                && (at_reset || t.first_frame == self.frame)
            {
                match self.slots.iter().position(|s| !s.active && !s.released) {
                    Some(k) => {
                        self.occupy(k, i);
                        slot = k;
                    }
                    None => self.overflow += 1,
                }
            }
            let s = if slot == FREE { *t.at(self.frame).expect("active") } else { self.slots[slot].driver.state };
            let at = self.crowd.push(&s, t.length, t.width, t.class);
            if slot != FREE {
                self.slots[slot].driver.at = at;
            }
            self.present.push((i, slot));
        }
    }

    /// Fill the history of slots that took control now: scans at the recorded states of the
    /// last `stack` frames (repeating the agent's first frame before it entered).
    fn fill_fresh(&mut self, mut info: Option<&mut [StepInfo]>) {
        let stack = self.cfg.stack;
        for k in 0..self.slots.len() {
            if !(self.slots[k].active && self.slots[k].fresh) {
                continue;
            }
            self.slots[k].fresh = false;
            if let Some(info) = info.as_deref_mut() {
                info[k] = StepInfo { occupied: true, entered: true, ..StepInfo::default() };
            }
            let track = self.slots[k].track;
            let frame = self.frame;
            let Self { slots, scene, scan_buf, past, crowd, rec, .. } = self;
            let d = &mut slots[k].driver;
            let (state, at) = (d.state, d.at);
            let t = &rec.tracks[track];
            for h in 0..stack {
                let f = frame.saturating_sub((stack - 1 - h) as u32).max(t.first_frame);
                if f == frame {
                    d.scan_into(h, scene, &state, crowd.shapes(), Some(at), scan_buf);
                } else {
                    // a frame in the past: everyone at the recorded state of that frame
                    past.clear();
                    let mut me = None;
                    for &i in rec.active(f) {
                        let tr = &rec.tracks[i as usize];
                        let j = past.push(tr.at(f).expect("active"), tr.length, tr.width, tr.class);
                        if i as usize == track {
                            me = Some(j);
                        }
                    }
                    let s = *t.at(f).expect("present");
                    d.scan_into(h, scene, &s, past.shapes(), me, scan_buf);
                }
            }
        }
    }

    /// The action that moves slot `k`'s agent to its recorded position at the next frame (the
    /// expert's action when the agent is where the recording has it); `None` for an empty slot
    /// or at the recording's last frame.
    pub fn expert_action(&self, k: usize) -> Option<[f64; 2]> {
        let s = self.slots.get(k).filter(|s| s.active)?;
        let next = self.rec.tracks[s.track].at(self.frame + 1)?;
        let st = &s.driver.state;
        let (dx, dy) = (next.x - st.x, next.y - st.y);
        let (sn, cs) = st.psi.sin_cos();
        Some([cs * dx + sn * dy, -sn * dx + cs * dy])
    }

    /// Advance one frame: controlled agents move by `actions[k]` (`(forward, left)` metres; empty
    /// slots ignore theirs), the others are played back. `info[k]` says what happened to slot `k`.
    pub fn step(&mut self, actions: &[[f64; 2]], info: &mut [StepInfo]) -> Result<(), SimError> {
        let n = self.slots.len();
        assert!(actions.len() >= n && info.len() >= n, "actions and info need one entry per slot");
        for (k, s) in self.slots.iter().enumerate() {
            let [dx, dy] = actions[k];
            if s.active && !(dx.is_finite() && dy.is_finite()) {
                return Err(SimError::Action { track: self.rec.tracks[s.track].id, frame: self.frame, dx, dy });
            }
        }
        self.advance(Some(actions), info);
        Ok(())
    }

    /// Advance one frame with every controlled agent moved to its recorded state at the next
    /// frame (position, velocity and heading: a replay of the data), the others played back.
    /// `info[k]` says what happened to slot `k`.
    pub fn step_replay(&mut self, info: &mut [StepInfo]) {
        assert!(info.len() >= self.slots.len(), "info needs one entry per slot");
        self.advance(None, info);
    }

    /// One frame: with `actions`, the motion model; without, the recorded next states.
    fn advance(&mut self, actions: Option<&[[f64; 2]]>, info: &mut [StepInfo]) {
        let n = self.slots.len();
        let dt = self.rec.dt;
        for (k, s) in self.slots.iter_mut().enumerate() {
            s.released = false;
            info[k] = StepInfo::default();
            if !s.active {
                continue;
            }
            match actions {
                Some(actions) => s.driver.drive(actions[k], self.cfg.motion, dt, &self.routes),
                None => {
                    let next = self.rec.tracks[s.track].at(self.frame + 1).copied().unwrap_or(s.driver.state);
                    s.driver.follow(next, &self.routes);
                }
            }
        }
        self.frame += 1;
        for (k, i) in info.iter_mut().enumerate().take(n) {
            let s = &self.slots[k];
            if s.active && self.frame > self.rec.tracks[s.track].last_frame() {
                *i = StepInfo { occupied: true, timeout: true, done: true, ..StepInfo::default() };
                self.release(k);
            }
        }
        self.rebuild_present(false);
        for k in 0..n {
            let Self { slots, scene, scan_buf, crowd, cfg, .. } = self;
            let s = &mut slots[k];
            if !s.active || s.fresh {
                continue;
            }
            let Sensed { collided, offroad, goal } = s.driver.sense(crowd, scene, scan_buf);
            let done = (goal && cfg.release_at_goal) || (cfg.end_on_collision && (collided || offroad));
            info[k] = StepInfo {
                occupied: true,
                entered: false,
                collided_agent: collided,
                offroad,
                goal,
                timeout: false,
                done,
            };
            if done {
                self.release(k);
            }
        }
        self.fill_fresh(Some(info));
    }
}

/// The median pace of a recording's vehicles over their whole tracks, m/s (`None`: no vehicle).
fn median_pace(rec: &Recording) -> Option<f64> {
    let mut v: Vec<f64> = rec
        .tracks
        .iter()
        .filter(|t| t.class.is_vehicle())
        .map(|t| t.pace(t.first_frame, rec.dt))
        .filter(|p| p.is_finite())
        .collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}
