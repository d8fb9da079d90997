//! The quick closed-loop check of a policy: each vehicle track of a recording is driven by the
//! policy's mean action from its first frame, alone among the played-back others, and its
//! distance to the recorded position is measured after 1, 5 and 20 s (while both still exist).

use super::net::Policy;
use super::ppo::mean_actions;
use crate::sim::record::Recording;
use crate::sim::routes::Routes;
use crate::sim::world::{Control, Env, SceneIndex, SimConfig, StepInfo};
use serde::Serialize;
use std::sync::Arc;

/// The times measured, seconds.
pub const TIMES_S: [f64; 3] = [1.0, 5.0, 20.0];

/// Distances to the expert after each of [`TIMES_S`].
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ClosedLoop {
    /// Tracks driven.
    pub tracks: usize,
    /// Per time: (tracks still driving and recorded then, mean distance m, median distance m).
    pub at: Vec<(usize, f64, f64)>,
    /// Tracks whose episode ended in a collision (agent or scene).
    pub collisions: usize,
    /// Tracks that reached their goal.
    pub goals: usize,
}

/// Drive up to `max_tracks` vehicle tracks (evenly spread over the recording) with the policy.
pub fn closed_loop(
    policy: &Policy,
    scene: &Arc<SceneIndex>,
    rec: &Arc<Recording>,
    routes: &Arc<Routes>,
    cfg: SimConfig,
    max_tracks: usize,
) -> anyhow::Result<ClosedLoop> {
    let tracks = super::env::vehicle_tracks(rec);
    let pick = tracks.len().div_ceil(max_tracks.max(1)).max(1);
    let chosen: Vec<usize> = tracks.iter().step_by(pick).map(|&(t, _)| t).collect();
    let steps: Vec<usize> = TIMES_S.iter().map(|s| (s / rec.dt).round() as usize).collect();
    let mut dists: Vec<Vec<f64>> = vec![Vec::new(); steps.len()];
    let (mut collisions, mut goals) = (0, 0);
    let cfg = SimConfig { end_on_collision: true, ..cfg };
    let mut env = Env::new(scene.clone(), rec.clone(), cfg, 1);
    env.set_routes(routes.clone());
    let len = env.layout().len();
    let shield = crate::sim::shield::Shield::of(env.layout());
    let mut obs = vec![0.0f32; len];
    let mut info = [StepInfo::default()];
    for &t in &chosen {
        let track = &rec.tracks[t];
        env.reset(track.first_frame, &Control::Tracks(vec![track.id]))?;
        let mut n = 0usize;
        while env.slot_track(0).is_some() && n < *steps.last().expect("times") {
            env.observe(0, &mut obs);
            let mut a = mean_actions(policy, &obs, len)[0];
            if let Some(s) = &shield {
                a = s.apply(&obs, a);
            }
            env.step(&[a], &mut info)?;
            n += 1;
            if info[0].done {
                collisions += (info[0].collided_agent || info[0].offroad) as usize;
                goals += info[0].goal as usize;
                break;
            }
            if let (Some(k), Some(s), Some(r)) =
                (steps.iter().position(|&x| x == n), env.slot_state(0), track.at(env.frame()))
            {
                dists[k].push((s.x - r.x).hypot(s.y - r.y));
            }
        }
    }
    let at = dists
        .into_iter()
        .map(|mut d| {
            d.sort_by(f64::total_cmp);
            let mean = if d.is_empty() { f64::NAN } else { d.iter().sum::<f64>() / d.len() as f64 };
            let median = d.get(d.len() / 2).copied().unwrap_or(f64::NAN);
            (d.len(), mean, median)
        })
        .collect();
    Ok(ClosedLoop { tracks: chosen.len(), at, collisions, goals })
}
