//! The open world: the simulator core driven from outside, for simulators that run exported
//! policies (SUMO, CARLA, a game engine). The simulator owns every road user; each frame it says
//! where the ones it keeps are and which ones enter under policy control, and this world moves
//! the controlled agents with the same motion model, checks, LiDAR history and observations as
//! the trainer's [`super::Env`] (`super::agent` is the one implementation both use).
//!
//! One frame, in the order the recording world does it:
//! 1. [`OpenWorld::frame`]`(others, entering)`: the road users of the new frame are the
//!    controlled agents at the states their last actions gave them, the agents entering now, and
//!    `others` (everyone else, at the simulator's states). For each agent that moved, the
//!    collision, off-road and goal checks and its new scan; each entering agent's history is
//!    filled with scans at its own past states where this world saw it before (as one of the
//!    `others`), repeating its first scan otherwise.
//! 2. [`OpenWorld::observe`] gives every agent's observation; the policy turns them into actions.
//! 3. [`OpenWorld::act`] moves every agent; the simulator reads the new states.
//!
//! Road users are ordered by id in every frame, as the recording orders its tracks, so a window
//! replayed through this world sees exactly what [`super::Env`] sees. [`OpenWorld::remove`]
//! stops controlling an agent from the next frame on (the frame it was removed in keeps it, as
//! the recording world keeps an agent in the frame it reaches its goal).
//!
//! The per-frame buffers (road users, crowd, past frames, scans) are kept and reused; a frame
//! still allocates its small lists of ids and of the checks it returns.

use super::agent::{Crowd, Driver, Sensed};
use super::{Goal, SceneIndex};
use crate::lidar::ScanBuffer;
use crate::obs::ObsLayout;
use crate::record::State;
use crate::routes::Routes;
use std::collections::VecDeque;
use std::sync::Arc;
use vibe_shared::{GroundPoint, RoadUserClass};

/// A road user the simulator moves itself, as it is in this frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadUser {
    /// Its id (unique among the road users and agents of a frame).
    pub id: u64,
    /// Its class.
    pub class: RoadUserClass,
    /// Box length, metres.
    pub length: f64,
    /// Box width, metres.
    pub width: f64,
    /// Position (m), velocity (m/s) and heading (rad) in the scene frame.
    pub state: State,
}

/// Where an agent is going.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GoalSpec {
    /// The scene's exit with this id.
    Exit(u32),
    /// A point (an agent that does not leave by an exit).
    Point(GroundPoint),
}

/// A road user handed to the policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentSpec {
    /// The road user (its id, class, box and state now).
    pub user: RoadUser,
    /// Its goal.
    pub goal: GoalSpec,
    /// The goal counts as reached within this distance of its region, metres (`None`: the
    /// world's goal radius).
    pub reach_m: Option<f64>,
    /// Its pace, the mean speed it should keep to its goal, m/s (`None`: the training data's
    /// median from the layout).
    pub pace: Option<f64>,
}

/// What is wrong with a frame, an agent or an action (nothing is changed when one is returned).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OpenError {
    /// Two road users of one frame have the same id.
    #[error("road user {0} appears twice in one frame (ids must be unique among agents and others)")]
    DuplicateId(u64),
    /// A value is NaN or infinite, or a size is not positive.
    #[error("road user {id}: {field} is {value}, expected a finite number{more}")]
    Bad {
        /// Road user id.
        id: u64,
        /// Which value.
        field: &'static str,
        /// The value.
        value: f64,
        /// Extra expectation.
        more: &'static str,
    },
    /// A goal exit the scene does not have.
    #[error("agent {id}: the scene has no exit {exit} (its exits: {exits:?})")]
    UnknownExit {
        /// Agent id.
        id: u64,
        /// Asked exit.
        exit: u32,
        /// The scene's exit ids.
        exits: Vec<u32>,
    },
    /// An agent that is not under control.
    #[error("agent {0} is not driven by the policy")]
    NotDriven(u64),
    /// No pace given and the layout has no default.
    #[error("agent {0}: the policy's observation carries a pace and none was given (the sidecar has no default)")]
    NoPace(u64),
    /// Not one action per agent.
    #[error("{got} actions for {agents} agents")]
    Actions {
        /// Actions given.
        got: usize,
        /// Agents under control.
        agents: usize,
    },
    /// An output buffer of the wrong length.
    #[error("the observation buffer holds {got} values, {agents} agents × {len} need {need}")]
    Buffer {
        /// Its length.
        got: usize,
        /// Agents.
        agents: usize,
        /// Observation length.
        len: usize,
        /// Needed.
        need: usize,
    },
}

#[derive(Debug, Clone)]
struct Agent {
    id: u64,
    driver: Driver,
    /// Took control in this frame: its history is filled, it has not moved.
    fresh: bool,
    /// Removed: gone from the next frame on.
    leaving: bool,
}

/// One road user of a past frame (for the history of agents that enter later).
#[derive(Debug, Clone, Copy)]
struct Seen {
    id: u64,
    class: RoadUserClass,
    length: f64,
    width: f64,
    state: State,
}

/// The simulator core for a simulator that owns the road users (see the module notes).
#[derive(Debug, Clone)]
pub struct OpenWorld {
    scene: Arc<SceneIndex>,
    routes: Arc<Routes>,
    layout: ObsLayout,
    goal_radius_m: f64,
    agents: Vec<Agent>,
    crowd: Crowd,
    /// The road users of this frame by id: (id, agent index or `None`, the user).
    order: Vec<(u64, Option<usize>, Seen)>,
    /// The last `stack - 1` frames' road users, oldest first.
    past: VecDeque<Vec<Seen>>,
    past_crowd: Crowd,
    scan_buf: ScanBuffer,
    frames: u64,
}

fn finite(id: u64, field: &'static str, v: f64) -> Result<f64, OpenError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(OpenError::Bad { id, field, value: v, more: "" })
    }
}

fn check_user(u: &RoadUser) -> Result<(), OpenError> {
    let s = &u.state;
    for (field, v) in [("x", s.x), ("y", s.y), ("vx", s.vx), ("vy", s.vy), ("psi", s.psi)] {
        finite(u.id, field, v)?;
    }
    for (field, v) in [("length", u.length), ("width", u.width)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(OpenError::Bad { id: u.id, field, value: v, more: " above 0" });
        }
    }
    Ok(())
}

impl OpenWorld {
    /// A world over `scene` for observations in `layout` (the policy's), with `routes` for the
    /// route waypoints (the policy's, from its sidecar), agents reaching their goal within
    /// `goal_radius_m` unless they say otherwise.
    pub fn new(scene: Arc<SceneIndex>, routes: Arc<Routes>, layout: ObsLayout, goal_radius_m: f64) -> Self {
        Self {
            scan_buf: ScanBuffer::new(&layout.lidar),
            scene,
            routes,
            goal_radius_m,
            agents: Vec::new(),
            crowd: Crowd::default(),
            order: Vec::new(),
            past: VecDeque::new(),
            past_crowd: Crowd::default(),
            layout,
            frames: 0,
        }
    }

    /// Forget every agent and every past frame (a new episode).
    pub fn clear(&mut self) {
        self.agents.clear();
        self.order.clear();
        self.past.clear();
        self.crowd.clear();
        self.frames = 0;
    }

    /// The observation layout.
    pub fn layout(&self) -> &ObsLayout {
        &self.layout
    }

    /// The routes of the route waypoints.
    pub fn routes(&self) -> &Arc<Routes> {
        &self.routes
    }

    /// The scene.
    pub fn scene(&self) -> &Arc<SceneIndex> {
        &self.scene
    }

    /// The agents under control, in the order of [`Self::observe`] and [`Self::act`]: (id, state).
    pub fn agents(&self) -> impl Iterator<Item = (u64, State)> + '_ {
        self.agents.iter().map(|a| (a.id, a.driver.state))
    }

    /// Agents under control.
    pub fn len(&self) -> usize {
        self.agents.len()
    }

    /// Whether no agent is under control.
    pub fn is_empty(&self) -> bool {
        self.agents.is_empty()
    }

    /// Whether agent `id` is within reach of its goal now.
    pub fn at_goal(&self, id: u64) -> Option<bool> {
        let a = self.agents.iter().find(|a| a.id == id)?;
        let d = &a.driver;
        Some(self.scene.within_reach(d.goal, d.state.position(), d.reach_m))
    }

    /// Put agent `id` at `state` before the next frame (the simulator could not move it where its
    /// action asked, or a test holds it to a reference); its route progress follows. The next
    /// frame's checks and scan are taken there.
    pub fn place(&mut self, id: u64, state: State) -> Result<(), OpenError> {
        check_user(&RoadUser { id, class: RoadUserClass::Car, length: 1.0, width: 1.0, state })?;
        let routes = &self.routes;
        match self.agents.iter_mut().find(|a| a.id == id && !a.leaving) {
            Some(a) => {
                a.driver.follow(state, routes);
                Ok(())
            }
            None => Err(OpenError::NotDriven(id)),
        }
    }

    /// Stop controlling agent `id` from the next frame on; its state now, if it was controlled.
    pub fn remove(&mut self, id: u64) -> Option<State> {
        let a = self.agents.iter_mut().find(|a| a.id == id && !a.leaving)?;
        a.leaving = true;
        Some(a.driver.state)
    }

    fn goal_of(&self, spec: &AgentSpec) -> Result<(Goal, f64), OpenError> {
        let id = spec.user.id;
        let goal = match spec.goal {
            GoalSpec::Exit(exit) => {
                let ids = self.scene.exit_ids();
                match ids.iter().position(|&e| e == exit) {
                    Some(k) => Goal::Exit(k),
                    None => return Err(OpenError::UnknownExit { id, exit, exits: ids }),
                }
            }
            GoalSpec::Point(p) => Goal::Point(GroundPoint::new(finite(id, "goal x", p.x)?, finite(id, "goal y", p.y)?)),
        };
        let reach = match spec.reach_m {
            Some(r) if r.is_finite() && r >= 0.0 => r,
            Some(r) => return Err(OpenError::Bad { id, field: "reach_m", value: r, more: " at least 0" }),
            None => self.goal_radius_m,
        };
        Ok((goal, reach))
    }

    /// Begin the next frame (see the module notes): `others` are the road users the simulator
    /// keeps, `entering` the ones it hands to the policy now. Returns, for each agent that moved
    /// since the last frame (in agent order), its id and what the checks found. Nothing changes
    /// when the input is refused.
    pub fn frame(&mut self, others: &[RoadUser], entering: &[AgentSpec]) -> Result<Vec<(u64, Sensed)>, OpenError> {
        // check everything first
        let mut goals = Vec::with_capacity(entering.len());
        for u in others.iter().chain(entering.iter().map(|e| &e.user)) {
            check_user(u)?;
        }
        for e in entering {
            let pace = match (e.pace, self.layout.pace, self.layout.pace_default_mps) {
                (Some(p), _, _) => finite(e.user.id, "pace", p)?,
                (None, true, Some(p)) => p,
                (None, true, None) => return Err(OpenError::NoPace(e.user.id)),
                (None, false, _) => 0.0,
            };
            let (goal, reach) = self.goal_of(e)?;
            goals.push((goal, reach, pace));
        }
        let mut ids: Vec<u64> = self.agents.iter().filter(|a| !a.leaving).map(|a| a.id).collect();
        ids.extend(others.iter().map(|u| u.id));
        ids.extend(entering.iter().map(|e| e.user.id));
        ids.sort_unstable();
        if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
            return Err(OpenError::DuplicateId(w[0]));
        }
        // the past frame joins the history; leaving agents go
        if self.layout.stack > 1 && self.frames > 0 {
            let mut seen = if self.past.len() + 1 >= self.layout.stack {
                self.past.pop_front().unwrap_or_default()
            } else {
                Vec::new()
            };
            seen.clear();
            seen.extend(self.order.iter().map(|o| o.2));
            self.past.push_back(seen);
        }
        self.frames += 1;
        self.agents.retain(|a| !a.leaving);
        for a in &mut self.agents {
            a.fresh = false;
        }
        for (e, (goal, reach_m, pace)) in entering.iter().zip(goals) {
            let mut d = Driver::new(&self.layout);
            d.state = e.user.state;
            (d.class, d.length, d.width) = (e.user.class, e.user.length, e.user.width);
            (d.goal, d.reach_m, d.pace) = (goal, reach_m, pace);
            d.route = d.pick_route(&self.scene, &self.routes);
            self.agents.push(Agent { id: e.user.id, driver: d, fresh: true, leaving: false });
        }
        // this frame's road users, by id
        self.order.clear();
        for (k, a) in self.agents.iter().enumerate() {
            let d = &a.driver;
            let seen = Seen { id: a.id, class: d.class, length: d.length, width: d.width, state: d.state };
            self.order.push((a.id, Some(k), seen));
        }
        for u in others {
            let seen = Seen { id: u.id, class: u.class, length: u.length, width: u.width, state: u.state };
            self.order.push((u.id, None, seen));
        }
        self.order.sort_unstable_by_key(|o| o.0);
        self.crowd.clear();
        for &(_, agent, u) in &self.order {
            let at = self.crowd.push(&u.state, u.length, u.width, u.class);
            if let Some(k) = agent {
                self.agents[k].driver.at = at;
            }
        }
        // checks and scans of the agents that moved, then the history of those that entered
        let stack = self.layout.stack.max(1);
        let mut sensed = Vec::with_capacity(self.agents.len());
        let Self { agents, crowd, scene, scan_buf, past, past_crowd, .. } = self;
        for a in agents.iter_mut().filter(|a| !a.fresh) {
            sensed.push((a.id, a.driver.sense(crowd, scene, scan_buf)));
        }
        for a in agents.iter_mut().filter(|a| a.fresh) {
            let (state, at) = (a.driver.state, a.driver.at);
            // the first of the last `stack - 1` frames in which this world saw it
            let first = past.iter().position(|f| f.iter().any(|u| u.id == a.id)).unwrap_or(past.len());
            for h in 0..stack {
                // scan h is `stack - 1 - h` frames before now: that past frame, or the first one
                // this world saw the agent in when it is older, or now (p == past.len())
                let back = stack - 1 - h;
                let p = (past.len() as isize - back as isize).max(first as isize) as usize;
                if p >= past.len() {
                    a.driver.scan_into(h, scene, &state, crowd.shapes(), Some(at), scan_buf);
                } else {
                    past_crowd.clear();
                    let mut me = None;
                    let mut mine = state;
                    for u in &past[p] {
                        let j = past_crowd.push(&u.state, u.length, u.width, u.class);
                        if u.id == a.id {
                            (me, mine) = (Some(j), u.state);
                        }
                    }
                    a.driver.scan_into(h, scene, &mine, past_crowd.shapes(), me, scan_buf);
                }
            }
        }
        Ok(sensed)
    }

    /// Every agent's observation, agent after agent (`len() × layout().len()` values).
    pub fn observe(&self, out: &mut [f32]) -> Result<(), OpenError> {
        let len = self.layout.len();
        let need = self.agents.len() * len;
        if out.len() != need {
            return Err(OpenError::Buffer { got: out.len(), agents: self.agents.len(), len, need });
        }
        for (a, o) in self.agents.iter().zip(out.chunks_exact_mut(len.max(1))) {
            a.driver.observe(&self.crowd, &self.scene, &self.routes, &self.layout, o);
        }
        Ok(())
    }

    /// Move every agent by its action (`(forward, left)` metres over one step, in agent order);
    /// the new states are in [`Self::agents`]. A non-finite action is refused before anyone moves.
    pub fn act(&mut self, actions: &[[f64; 2]]) -> Result<(), OpenError> {
        if actions.len() != self.agents.len() {
            return Err(OpenError::Actions { got: actions.len(), agents: self.agents.len() });
        }
        for (a, act) in self.agents.iter().zip(actions) {
            finite(a.id, "forward action", act[0])?;
            finite(a.id, "left action", act[1])?;
        }
        let (motion, dt) = (self.layout.motion, self.layout.dt);
        for (a, &act) in self.agents.iter_mut().zip(actions) {
            a.driver.drive(act, motion, dt, &self.routes);
        }
        Ok(())
    }
}
