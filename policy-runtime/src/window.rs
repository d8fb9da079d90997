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
use vibe_shared::formats::trajectory::{read_trajectories, write_trajectories, TrajectoryRow, TrajectoryTable};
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
    let table = read_trajectories(path).map_err(|e| Error::file(path, e.to_string()))?;
    let points: Vec<TrajectoryPoint> = table.points().copied().collect();
    let scene = rt.scene();
    Recording::with_checks(&points, Default::default(), Some((&scene.grid, scene.offroad_tolerance_m)))
        .map_err(|e| Error::file(path, e.to_string()))
}

/// Drive every vehicle of `rec` with `rt` (see the module notes); with `leave_at_goal` false a
/// vehicle that reaches its goal drives on until its recorded last row.
pub fn drive(rt: &mut Runtime, rec: &Recording, leave_at_goal: bool) -> Result<Rollout, Error> {
    drive_following(rt, rec, leave_at_goal, None)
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
    let (start, end) = (rec.first_frame, rec.last_frame());
    let user = |t: usize, s: State| {
        let tr = &rec.tracks[t];
        RoadUser { id: u64::from(tr.id), class: tr.class, length: tr.length, width: tr.width, state: s }
    };
    let mut out = Rollout { start, ..Rollout::default() };
    // driven agents: id → (track, state now)
    let mut driven: BTreeMap<u64, (usize, State)> = BTreeMap::new();
    let mut left: BTreeSet<usize> = BTreeSet::new();
    let (mut others, mut entering) = (Vec::new(), Vec::new());
    for f in start..=end {
        // after its recorded last row a driven vehicle leaves
        let ended: Vec<u64> =
            driven.iter().filter(|(_, (t, _))| rec.tracks[*t].last_frame() < f).map(|(&id, _)| id).collect();
        for id in ended {
            rt.remove(id);
            if let Some((t, _)) = driven.remove(&id) {
                left.insert(t);
            }
        }
        others.clear();
        entering.clear();
        for &t in rec.active(f) {
            let t = t as usize;
            let tr = &rec.tracks[t];
            let id = u64::from(tr.id);
            if left.contains(&t) {
                continue;
            }
            if let Some(&(_, s)) = driven.get(&id) {
                out.points.push(rec.point(t, f, &s));
                out.controlled.push(true);
                continue;
            }
            let s = *tr.at(f).expect("active");
            let enters = tr.class.is_vehicle() && (f == start || tr.first_frame == f);
            out.points.push(rec.point(t, f, &s));
            out.controlled.push(enters);
            if enters {
                let last = tr.states.last().expect("tracks have states").position();
                let (goal, reach) = rt.goal_of_end(last);
                let pace = Some(tr.pace(f, rec.dt)).filter(|_| rt.sidecar().layout.pace);
                entering.push(AgentSpec { user: user(t, s), goal, reach_m: Some(reach), pace });
                driven.insert(id, (t, s));
                out.driven += 1;
            } else {
                others.push(user(t, s));
            }
        }
        if f == end {
            break;
        }
        if let Some(r) = reference {
            for (&id, (t, s)) in driven.iter_mut() {
                if let Some(&want) = r.get(&(rec.tracks[*t].id, f)) {
                    if want != *s && !entering.iter().any(|e| e.user.id == id) {
                        rt.place(id, want)?;
                        *s = want;
                    }
                }
            }
        }
        let steps = rt.step(&others, &entering)?;
        out.agent_steps += steps.len() as u64;
        let mut arrived = Vec::new();
        let mut worst = 0.0f64;
        for s in steps {
            if let (Some(r), Some(&(t, _))) = (reference, driven.get(&s.id)) {
                if let Some(want) = r.get(&(rec.tracks[t].id, f + 1)) {
                    worst = worst.max((want.x - s.state.x).hypot(want.y - s.state.y));
                }
            }
            if let Some(d) = driven.get_mut(&s.id) {
                d.1 = s.state;
            }
            if leave_at_goal && s.sensed.goal {
                arrived.push(s.id);
            }
        }
        if reference.is_some() {
            out.step_error_m.push(worst);
        }
        for id in arrived {
            rt.remove(id);
            if let Some((t, _)) = driven.remove(&id) {
                left.insert(t);
            }
        }
    }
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
    write_trajectories(path, &table).map_err(|e| Error::file(path, e.to_string()))
}
