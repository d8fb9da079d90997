//! A recorded window driven by the runtime the way `vibe-train rollout` drives it: every vehicle
//! enters under the policy at its first row in the window (the ones present at the start at
//! once), at its recorded state; pedestrians and other road users are replayed as recorded; a
//! driven vehicle leaves after its recorded last row, or where it reaches its goal (unless told
//! to stay). This is the reference loop for a simulator integration (the SUMO example follows
//! it step for step), and the tests check that it writes the trajectories `vibe-train rollout`
//! writes for the same window and policy.

use crate::{AgentSpec, Error, RoadUser, Runtime, State};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use vibe_shared::formats::trajectory::{write_trajectories, TrajectoryRow, TrajectoryTable};
use vibe_shared::TrajectoryPoint;
use vibe_sim::record::Recording;

/// A simulated window: every road user's row at every frame, and whether the policy drove it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rollout {
    /// The rows, frame by frame, road users in id order within a frame.
    pub points: Vec<TrajectoryPoint>,
    /// `controlled[i]`: row `i` is a driven agent's.
    pub controlled: Vec<bool>,
    /// Vehicles driven.
    pub driven: usize,
    /// Agent-steps taken (driven agents summed over the steps).
    pub agent_steps: u64,
    /// The window's first frame.
    pub start: u32,
    /// Following a reference ([`drive_following`]): for each step, the largest distance between
    /// where a driven agent's action took it and where the reference has it one frame later.
    pub step_error_m: Vec<f64>,
}

/// States of a reference rollout by (track id, frame).
pub type Reference = BTreeMap<(u32, u32), State>;

/// The states of a simulated window as a [`Reference`].
pub fn reference(points: &[TrajectoryPoint]) -> Reference {
    points.iter().map(|p| ((p.track_id, p.frame_id), State::of(p))).collect()
}

/// Read a window (trajectory CSV) as the trainer's evaluation reads it, with the runtime's scene
/// for the off-road check of the first rows.
pub fn read_window(path: &Path, rt: &Runtime) -> Result<Recording, Error> {
    Ok(rt.scene().read_window(path)?)
}

/// Drive every vehicle of `rec` with `rt` (see the module notes); with `leave_at_goal` false a
/// vehicle that reaches its goal drives on until its recorded last row.
pub fn drive(rt: &mut Runtime, rec: &Recording, leave_at_goal: bool) -> Result<Rollout, Error> {
    drive_following(rt, rec, leave_at_goal, None)
}

/// One frame of a window as a simulator loop needs it ([`Feed::frame`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    /// The frame.
    pub frame: u32,
    /// Driven vehicles whose recording ended before this frame: they leave now (stop driving
    /// them and take them out of the simulator).
    pub ended: Vec<u64>,
    /// The road users the simulator moves as recorded (pedestrians, cyclists, and vehicles not
    /// driven), at their recorded states now.
    pub others: Vec<RoadUser>,
    /// The vehicles the policy drives from now on, at their recorded states now.
    pub entering: Vec<AgentSpec>,
    /// Every road user's row of this frame (driven ones at their state as the loop reported it),
    /// and whether it is driven.
    pub rows: Vec<(TrajectoryPoint, bool)>,
}

/// The bookkeeping of a window driven by a loop: who enters, who is replayed, who leaves, by
/// the rules of [`drive`]. [`drive`] uses it; so does the SUMO example (through the Python
/// module), so the two loops cannot differ.
#[derive(Debug, Clone)]
pub struct Feed<R: std::ops::Deref<Target = Recording>> {
    rec: R,
    /// id → (track, state now).
    driven: BTreeMap<u64, (usize, State)>,
    left: BTreeSet<usize>,
    next: u32,
    /// Vehicles handed to the policy so far.
    pub driven_total: usize,
}

impl<R: std::ops::Deref<Target = Recording>> Feed<R> {
    /// A feed from the window's first frame (`rec`: a `&Recording`, or an `Arc` to own it).
    pub fn new(rec: R) -> Self {
        let next = rec.first_frame;
        Self { rec, driven: BTreeMap::new(), left: BTreeSet::new(), next, driven_total: 0 }
    }

    /// The window's first and last frames.
    pub fn frames(&self) -> (u32, u32) {
        (self.rec.first_frame, self.rec.last_frame())
    }

    /// Where driven vehicle `id` is now (the loop says so after each step).
    pub fn moved(&mut self, id: u64, state: State) {
        if let Some(d) = self.driven.get_mut(&id) {
            d.1 = state;
        }
    }

    /// Driven vehicle `id` reached its goal and leaves (from the next frame on).
    pub fn arrived(&mut self, id: u64) {
        if let Some((t, _)) = self.driven.remove(&id) {
            self.left.insert(t);
        }
    }

    /// The state of driven vehicle `id` as the feed has it.
    pub fn state(&self, id: u64) -> Option<State> {
        self.driven.get(&id).map(|d| d.1)
    }

    /// The track of driven vehicle `id`.
    pub fn track(&self, id: u64) -> Option<u32> {
        self.driven.get(&id).map(|d| self.rec.tracks[d.0].id)
    }

    /// The next frame (`None` after the last), with `rt` for the goals of entering vehicles.
    pub fn frame(&mut self, rt: &Runtime) -> Option<Frame> {
        let Self { rec, driven, left, next, driven_total } = self;
        let rec: &Recording = rec;
        let f = *next;
        if f > rec.last_frame() {
            return None;
        }
        *next += 1;
        let mut out = Frame { frame: f, ..Frame::default() };
        // after its recorded last row a driven vehicle leaves
        out.ended = driven.iter().filter(|(_, (t, _))| rec.tracks[*t].last_frame() < f).map(|(&id, _)| id).collect();
        for id in &out.ended {
            if let Some((t, _)) = driven.remove(id) {
                left.insert(t);
            }
        }
        let user = |t: usize, s: State| {
            let tr = &rec.tracks[t];
            RoadUser { id: u64::from(tr.id), class: tr.class, length: tr.length, width: tr.width, state: s }
        };
        for &t in rec.active(f) {
            let t = t as usize;
            let tr = &rec.tracks[t];
            let id = u64::from(tr.id);
            if left.contains(&t) {
                continue;
            }
            if let Some(&(_, s)) = driven.get(&id) {
                out.rows.push((rec.point(t, f, &s), true));
                continue;
            }
            let s = *tr.at(f).expect("active");
            let enters = tr.class.is_vehicle() && (f == rec.first_frame || tr.first_frame == f);
            out.rows.push((rec.point(t, f, &s), enters));
            if enters {
                let last = tr.states.last().expect("tracks have states").position();
                let (goal, reach) = rt.goal_of_end(last);
                let pace = Some(tr.pace(f, rec.dt)).filter(|_| rt.sidecar().layout.pace);
                out.entering.push(AgentSpec { user: user(t, s), goal, reach_m: Some(reach), pace });
                driven.insert(id, (t, s));
                *driven_total += 1;
            } else {
                out.others.push(user(t, s));
            }
        }
        Some(out)
    }
}

/// [`drive`], with every driven agent put back at `reference`'s state before each step (where
/// the reference has it): each step is then the policy's one step from the reference's state,
/// and [`Rollout::step_error_m`] says how far that step lands from the reference's next state.
/// This separates "the same observation, action and motion" from the closed loop's
/// amplification of small differences.
pub fn drive_following(
    rt: &mut Runtime,
    rec: &Recording,
    leave_at_goal: bool,
    reference: Option<&Reference>,
) -> Result<Rollout, Error> {
    let mut out = Rollout { start: rec.first_frame, ..Rollout::default() };
    let mut feed = Feed::new(rec);
    let end = rec.last_frame();
    while let Some(fr) = feed.frame(rt) {
        let f = fr.frame;
        for id in &fr.ended {
            rt.remove(*id);
        }
        for (p, c) in &fr.rows {
            out.points.push(*p);
            out.controlled.push(*c);
        }
        if f == end {
            break;
        }
        if let Some(r) = reference {
            for (id, track) in rt.agents().map(|(id, _)| (id, feed.track(id))).collect::<Vec<_>>() {
                let (Some(track), Some(now)) = (track, feed.state(id)) else { continue };
                if let Some(&want) = r.get(&(track, f)) {
                    if want != now && !fr.entering.iter().any(|e| e.user.id == id) {
                        rt.place(id, want)?;
                        feed.moved(id, want);
                    }
                }
            }
        }
        let steps = rt.step(&fr.others, &fr.entering)?;
        out.agent_steps += steps.len() as u64;
        let mut arrived = Vec::new();
        let mut worst = 0.0f64;
        for s in steps {
            if let (Some(r), Some(track)) = (reference, feed.track(s.id)) {
                if let Some(want) = r.get(&(track, f + 1)) {
                    worst = worst.max((want.x - s.state.x).hypot(want.y - s.state.y));
                }
            }
            feed.moved(s.id, s.state);
            if leave_at_goal && s.sensed.goal {
                arrived.push(s.id);
            }
        }
        if reference.is_some() {
            out.step_error_m.push(worst);
        }
        for id in arrived {
            rt.remove(id);
            feed.arrived(id);
        }
    }
    out.driven = feed.driven_total;
    Ok(out)
}

/// Write a rollout as trajectory CSV with `vibe-train rollout`'s columns (the data's, then
/// `controlled`, `window_start`, `policy`).
pub fn write(path: &Path, rollout: &Rollout, policy: &str) -> Result<(), Error> {
    let policy = policy.replace([',', '"', '\n'], "_");
    let rows = (rollout.points.iter().zip(&rollout.controlled))
        .map(|(p, &c)| TrajectoryRow {
            point: *p,
            extra: vec![(c as u8).to_string(), rollout.start.to_string(), policy.clone()],
        })
        .collect();
    let table =
        TrajectoryTable { extra_columns: vec!["controlled".into(), "window_start".into(), "policy".into()], rows };
    Ok(write_trajectories(path, &table)?)
}
