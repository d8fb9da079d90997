//! One controlled agent and the road users around it, as both worlds hold them: the recording
//! world ([`super::Env`], training and evaluation) and the open world of a simulator
//! ([`super::open::OpenWorld`], the policy runtime). The motion model, the checks after a move,
//! the LiDAR history and the observation are written once, here, so the two cannot drift.

use super::{Goal, SceneIndex, MOVE_EPS};
use crate::ahead;
use crate::collision::OrientedBox;
use crate::lidar::{AgentShape, ScanBuffer};
use crate::obs::{arc_step, max_curvature, Motion, ObsLayout, SCALARS};
use crate::record::State;
use crate::routes::{RouteProgress, Routes};
use vibe_shared::{GroundPoint, RoadUserClass};

/// The road users present in one frame, controlled or not: their LiDAR shapes, their boxes and
/// whether each is a pedestrian or cyclist. Index `i` is the same road user in every list.
#[derive(Debug, Clone, Default)]
pub struct Crowd {
    shapes: Vec<AgentShape>,
    boxes: Vec<OrientedBox>,
    vulnerable: Vec<bool>,
}

impl Crowd {
    /// An empty crowd with room for `n` road users.
    pub fn with_capacity(n: usize) -> Self {
        Self { shapes: Vec::with_capacity(n), boxes: Vec::with_capacity(n), vulnerable: Vec::with_capacity(n) }
    }

    /// Forget everyone (keeps the memory).
    pub fn clear(&mut self) {
        self.shapes.clear();
        self.boxes.clear();
        self.vulnerable.clear();
    }

    /// Add a road user of `class`, `length` × `width` metres, at state `s`; returns its index.
    pub fn push(&mut self, s: &State, length: f64, width: f64, class: RoadUserClass) -> usize {
        let b = OrientedBox { centre: s.position(), heading: s.psi, length, width };
        self.shapes.push(AgentShape { centre: b.centre, radius: b.radius(), corners: b.corners(), vx: s.vx, vy: s.vy });
        self.boxes.push(b);
        self.vulnerable.push(!class.is_vehicle());
        self.boxes.len() - 1
    }

    /// Road users present.
    pub fn len(&self) -> usize {
        self.boxes.len()
    }

    /// Whether nobody is present.
    pub fn is_empty(&self) -> bool {
        self.boxes.is_empty()
    }

    /// Their LiDAR shapes.
    pub fn shapes(&self) -> &[AgentShape] {
        &self.shapes
    }

    /// Their boxes.
    pub fn boxes(&self) -> &[OrientedBox] {
        &self.boxes
    }

    /// Whether road user `me`'s box overlaps anyone else's.
    pub fn collides(&self, me: usize) -> bool {
        let mine = &self.boxes[me];
        self.boxes.iter().enumerate().any(|(j, b)| j != me && b.overlaps(mine, 0.0))
    }
}

/// What the checks after a move found for one agent ([`Driver::sense`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Sensed {
    /// Its box overlaps another road user's.
    pub collided: bool,
    /// It (a vehicle) is off-road.
    pub offroad: bool,
    /// It is within reach of its goal.
    pub goal: bool,
}

/// A controlled agent: its state, where it is going, and the scans its observation remembers.
#[derive(Debug, Clone)]
pub struct Driver {
    /// Where it is now.
    pub state: State,
    /// Its class (the curvature limit of the arc motion; vehicles can be off-road).
    pub class: RoadUserClass,
    /// Its box length, metres.
    pub length: f64,
    /// Its box width, metres.
    pub width: f64,
    /// Its goal.
    pub goal: Goal,
    /// The goal is reached within this distance of its region, metres.
    pub reach_m: f64,
    /// Its route to the goal and its progress on it.
    pub route: Option<RouteProgress>,
    /// Its pace (the observation's tempo), m/s.
    pub pace: f64,
    /// Its index in the crowd of this frame.
    pub at: usize,
    /// `stack` scans of `scan_len` values, ring-ordered; `head` is the oldest.
    history: Vec<f32>,
    head: usize,
    stack: usize,
    scan_len: usize,
}

impl Driver {
    /// An agent at rest at the origin with an empty history, for `layout`'s scans.
    pub fn new(layout: &ObsLayout) -> Self {
        Self {
            state: State { x: 0.0, y: 0.0, vx: 0.0, vy: 0.0, psi: 0.0 },
            class: RoadUserClass::Car,
            length: 0.0,
            width: 0.0,
            goal: Goal::Point(GroundPoint::new(0.0, 0.0)),
            reach_m: 0.0,
            route: None,
            pace: 0.0,
            at: 0,
            history: vec![0.0; layout.lidar_len()],
            head: 0,
            stack: layout.stack.max(1),
            scan_len: layout.scan_len(),
        }
    }

    /// The route waypoints' route for this agent's goal from where it stands (`None` without
    /// routes, or when none fits).
    pub fn pick_route(&self, scene: &SceneIndex, routes: &Routes) -> Option<RouteProgress> {
        let (exit, point) = match self.goal {
            Goal::Exit(e) => (Some(scene.exit_id(e)), self.state.position()),
            Goal::Point(q) => (None, q),
        };
        routes.pick(exit, point, self.state.position(), self.state.psi)
    }

    /// Move by `action` (`(forward, left)` metres over one step of `dt` seconds) under `motion`
    /// (see [`Motion`]); its velocity becomes the displacement over `dt`, its route progress
    /// follows.
    pub fn drive(&mut self, action: [f64; 2], motion: Motion, dt: f64, routes: &Routes) {
        let [f, l] = action;
        let (f, l, turn) = match motion {
            Motion::Chord => (f, l, None),
            Motion::Arc => {
                let (f, l, dpsi) = arc_step(f, l, max_curvature(self.class));
                (f, l, Some(dpsi))
            }
        };
        let s = &mut self.state;
        let (sn, cs) = s.psi.sin_cos();
        let (dx, dy) = (cs * f - sn * l, sn * f + cs * l);
        s.x += dx;
        s.y += dy;
        s.vx = dx / dt;
        s.vy = dy / dt;
        match turn {
            Some(dpsi) => s.psi = crate::path::wrap_angle(s.psi + dpsi),
            None if dx.hypot(dy) > MOVE_EPS => s.psi = dy.atan2(dx),
            None => {}
        }
        self.route = self.route.map(|r| routes.advance(r, self.state.position()));
    }

    /// Take `next` as the new state (a replay of the data), its route progress following.
    pub fn follow(&mut self, next: State, routes: &Routes) {
        self.state = next;
        self.route = self.route.map(|r| routes.advance(r, self.state.position()));
    }

    /// After a move, with `crowd` the road users of the new frame (this agent at index
    /// [`Self::at`]): the collision, off-road and goal checks, and the new scan appended to the
    /// history (the layout's `stack` scans are kept).
    pub fn sense(&mut self, crowd: &Crowd, scene: &SceneIndex, buf: &mut ScanBuffer) -> Sensed {
        let me = self.at;
        let collided = crowd.collides(me);
        let p = self.state.position();
        let offroad = self.class.is_vehicle() && scene.off_road(p);
        let goal = scene.within_reach(self.goal, p, self.reach_m);
        let n = self.scan_len;
        let out = &mut self.history[self.head * n..(self.head + 1) * n];
        let s = &self.state;
        scene.lidar.scan(p, s.psi, s.vx, s.vy, crowd.shapes(), Some(me), buf, out);
        self.head = (self.head + 1) % self.stack;
        Sensed { collided, offroad, goal }
    }

    /// Start the history afresh: scan `h` (0 = oldest of the layout's `stack`) is taken at state
    /// `s` among `shapes` (the agent itself at index `me`); the next [`Self::sense`] overwrites
    /// scan 0.
    pub fn scan_into(
        &mut self,
        h: usize,
        scene: &SceneIndex,
        s: &State,
        shapes: &[AgentShape],
        me: Option<usize>,
        buf: &mut ScanBuffer,
    ) {
        self.head = 0;
        let n = self.scan_len;
        let out = &mut self.history[h * n..(h + 1) * n];
        scene.lidar.scan(s.position(), s.psi, s.vx, s.vy, shapes, me, buf, out);
    }

    /// Write this agent's observation in `layout` into `out` (`layout.len()` values): the
    /// stacked scans oldest first, the scalars, the goal exit's one-hot, the route waypoints, the
    /// pace and the path-ahead block, among `crowd` (the road users of this frame).
    pub fn observe(&self, crowd: &Crowd, scene: &SceneIndex, routes: &Routes, layout: &ObsLayout, out: &mut [f32]) {
        debug_assert_eq!(out.len(), layout.len());
        let (n, stack) = (self.scan_len, self.stack);
        for h in 0..stack {
            let src = (self.head + h) % stack;
            out[h * n..(h + 1) * n].copy_from_slice(&self.history[src * n..(src + 1) * n]);
        }
        let tail = &mut out[layout.lidar_len()..];
        let st = &self.state;
        let p = st.position();
        let g = scene.goal_nearest(self.goal, p);
        let (gx, gy) = (g.x - p.x, g.y - p.y);
        let dist = gx.hypot(gy);
        let (sn, cs) = st.psi.sin_cos();
        let (bx, by) = (cs * gx + sn * gy, -sn * gx + cs * gy);
        let (bc, bs) = if dist > 1e-9 { (bx / dist, by / dist) } else { (1.0, 0.0) };
        let scalars = [cs, sn, st.speed(), dist, bc, bs];
        for (o, v) in tail.iter_mut().zip(scalars) {
            *o = v as f32;
        }
        let hot = &mut tail[SCALARS.len()..SCALARS.len() + layout.exit_ids.len()];
        hot.iter_mut().for_each(|v| *v = 0.0);
        if let Goal::Exit(e) = self.goal {
            hot[e] = 1.0;
        }
        let along = self.ahead_of(scene, routes);
        let route = &mut out[layout.route_offset()..];
        for (i, &d) in layout.route_ahead_m.iter().enumerate() {
            let w = along(d);
            let (wx, wy) = (w.x - p.x, w.y - p.y);
            route[2 * i] = (cs * wx + sn * wy) as f32;
            route[2 * i + 1] = (-sn * wx + cs * wy) as f32;
        }
        if let Some(i) = layout.pace_offset() {
            out[i] = self.pace as f32;
        }
        if let Some(i) = layout.path_offset() {
            out[i..i + ahead::LEN].copy_from_slice(&self.path_ahead(crowd, layout, &along));
        }
    }

    /// Where this agent's path goes: the point `d` metres ahead along its route to the goal;
    /// without a route, along the straight line to its goal region (straight on when it is there).
    fn ahead_of<'a>(&self, scene: &SceneIndex, routes: &'a Routes) -> impl Fn(f64) -> GroundPoint + 'a {
        let (p, route) = (self.state.position(), self.route);
        let (ux, uy) = match route {
            Some(_) => (0.0, 0.0),
            None => {
                let g = scene.goal_nearest(self.goal, p);
                let (gx, gy) = (g.x - p.x, g.y - p.y);
                let dist = gx.hypot(gy);
                if dist > 1e-9 {
                    (gx / dist, gy / dist)
                } else {
                    let (sn, cs) = self.state.psi.sin_cos();
                    (cs, sn)
                }
            }
        };
        move |d| match route {
            Some(r) => routes.ahead(r, d),
            None => GroundPoint::new(p.x + ux * d, p.y + uy * d),
        }
    }

    /// The path-ahead block ([`crate::ahead`]) along `along` (its [`Self::ahead_of`]) among
    /// everyone else in `crowd`; allocates nothing.
    fn path_ahead(&self, crowd: &Crowd, layout: &ObsLayout, along: impl Fn(f64) -> GroundPoint) -> [f32; ahead::LEN] {
        let range = layout.lidar.range;
        let mut path = [GroundPoint::new(0.0, 0.0); ahead::SAMPLES];
        for (j, q) in path.iter_mut().enumerate() {
            *q = along(range * j as f64 / (ahead::SAMPLES - 1) as f64);
        }
        let others = (0..crowd.len()).filter(|&j| j != self.at).map(|j| ahead::Other {
            footprint: crowd.boxes[j],
            vx: crowd.shapes[j].vx,
            vy: crowd.shapes[j].vy,
            vulnerable: crowd.vulnerable[j],
        });
        let s = &self.state;
        let me = ahead::Me { half_length: 0.5 * self.length, half_width: 0.5 * self.width, vx: s.vx, vy: s.vy };
        ahead::features(&me, &path, others, range, layout.path_priority)
    }
}
