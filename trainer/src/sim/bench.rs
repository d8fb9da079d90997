//! `vibe-train bench sim`: simulator throughput — agent-steps per second with full observations
//! (64-beam pseudo-LiDAR stack, scalars, goal one-hot) at a given number of controlled agents per
//! scene, over a batch of environments, at given thread counts.
//!
//! The traffic is the built-in roundabout's expert. For more agents than one run of it holds at a
//! time, independent runs (other seeds) are overlaid in one recording with distinct ids; their
//! agents overlap each other, which makes scans and collision checks see more, not less. Every
//! vehicle takes a slot as it enters (up to the slot count) and is driven by the expert's own
//! actions, so agents stay on their routes; an agent-step is one occupied slot stepped and
//! observed.

use super::lidar::LidarConfig;
use super::record::Recording;
use super::world::{Control, Env, SceneIndex, SimConfig, StepInfo};
use super::Batch;
use crate::synth::builtin;
use crate::synth::expert::{simulate, ExpertConfig};
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::sync::Arc;
use std::time::Instant;
use vibe_shared::TrajectoryPoint;

/// One measured condition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimBenchRow {
    /// Slots (controlled agents) per scene asked for.
    pub agents: usize,
    /// Mean occupied slots per environment over the run.
    pub mean_controlled: f64,
    /// Mean agents present per scene (controlled and played back).
    pub mean_present: f64,
    /// Observations carry the path-ahead block.
    pub path_ahead: bool,
    /// Rayon threads.
    pub threads: usize,
    /// Environments in the batch.
    pub envs: usize,
    /// Agent-steps per second.
    pub agent_steps_per_s: f64,
    /// Microseconds per agent-step (per thread: wall time × threads / agent-steps).
    pub us_per_agent_step_thread: f64,
}

/// Overlay `copies` independent expert runs of `seconds` (seeds `seed`, `seed + 1`, …).
pub fn overlaid_traffic(copies: usize, seconds: f64, seed: u64) -> Result<Vec<TrajectoryPoint>> {
    let mut all = Vec::new();
    for c in 0..copies {
        let cfg = ExpertConfig { seed: seed + c as u64, duration_s: seconds, ..ExpertConfig::default() };
        let pts = simulate(cfg).context("expert traffic")?;
        all.extend(pts.into_iter().map(|mut p| {
            p.track_id += 1_000_000 * c as u32;
            p
        }));
    }
    Ok(all)
}

/// Measure `agents × path_ahead × threads` conditions with `envs` environments stepped `steps`
/// times each.
pub fn run(
    agents: &[usize],
    threads: &[usize],
    envs: usize,
    steps: usize,
    seed: u64,
    path_ahead: &[bool],
) -> Result<Vec<SimBenchRow>> {
    let scene = Arc::new(SceneIndex::new(builtin::scene(), LidarConfig::default()).context("indexing the scene")?);
    let mut rows = Vec::new();
    for &n in agents {
        // about 12 vehicles are present at a time in one default run; overlay enough runs
        let copies = n.div_ceil(8).max(1);
        let seconds = 120.0 + steps as f64 / 15.0 + 30.0;
        let rec = Arc::new(Recording::new(&overlaid_traffic(copies, seconds, seed)?).context("recording")?);
        for (&path, &t) in path_ahead.iter().flat_map(|p| threads.iter().map(move |t| (p, t))) {
            let cfg = SimConfig { end_on_collision: false, path, ..SimConfig::default() };
            let pool = rayon::ThreadPoolBuilder::new().num_threads(t).build().context("thread pool")?;
            let mut batch = Batch::new(
                (0..envs)
                    .map(|e| {
                        let mut env = Env::new(scene.clone(), rec.clone(), cfg, n);
                        // start past the warm-up, each environment at another moment
                        let f = rec.first_frame + 900 + (e as u32 * 97) % 600;
                        env.reset(f, &Control::Vehicles).map(|_| env)
                    })
                    .collect::<Result<Vec<_>, _>>()
                    .context("reset")?,
            );
            let rows_n = batch.rows();
            let mut actions = vec![[0.0; 2]; rows_n];
            let mut info = vec![StepInfo::default(); rows_n];
            let mut obs = vec![0.0f32; rows_n * batch.layout().len()];
            let (mut agent_steps, mut present) = (0u64, 0u64);
            let t0 = Instant::now();
            pool.install(|| -> Result<()> {
                for _ in 0..steps {
                    batch.expert_actions(&mut actions);
                    batch.step(&actions, &mut info, &mut obs)?;
                    agent_steps += info.iter().filter(|i| i.occupied).count() as u64;
                    present += batch.envs().iter().map(|e| e.agents().count() as u64).sum::<u64>();
                }
                Ok(())
            })?;
            let wall = t0.elapsed().as_secs_f64();
            let per_env_steps = (steps * envs) as f64;
            rows.push(SimBenchRow {
                agents: n,
                mean_controlled: agent_steps as f64 / per_env_steps,
                mean_present: present as f64 / per_env_steps,
                path_ahead: path,
                threads: t,
                envs,
                agent_steps_per_s: agent_steps as f64 / wall,
                us_per_agent_step_thread: wall * t as f64 * 1e6 / agent_steps.max(1) as f64,
            });
        }
    }
    Ok(rows)
}

/// The rows as a Markdown table.
pub fn markdown(rows: &[SimBenchRow]) -> String {
    let mut s = String::from(
        "| agents per scene (slots) | mean controlled | mean present | path ahead | threads | envs | agent-steps/s | µs per agent-step per thread |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {:.1} | {:.1} | {} | {} | {} | {:.0} | {:.2} |",
            r.agents,
            r.mean_controlled,
            r.mean_present,
            if r.path_ahead { "on" } else { "off" },
            r.threads,
            r.envs,
            r.agent_steps_per_s,
            r.us_per_agent_step_thread
        );
    }
    s
}
