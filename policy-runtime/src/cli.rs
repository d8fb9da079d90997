//! The `vibe-policy` command line: `rollout` (a recorded window driven by the runtime, as
//! `vibe-train rollout` drives it; `--follow` checks it step by step against another rollout)
//! and `bench` (agent-steps per second beside the trainer's simulator core).

use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// Run an exported vibe policy (policy.onnx + policy.json) outside the trainer, with exactly the
/// trainer's observation and motion code and ONNX Runtime for the network.
#[derive(Parser, Debug)]
#[command(name = "vibe-policy", version, about, long_about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// What both commands drive: a policy, its scene, a recorded window.
#[derive(clap::Args, Debug)]
pub struct Inputs {
    /// The exported policy (its .json sidecar beside it).
    #[arg(long)]
    policy: PathBuf,
    /// The scene map (GeoJSON) the policy was trained on.
    #[arg(long)]
    scene: PathBuf,
    /// The window: trajectory CSV.
    #[arg(long)]
    window: PathBuf,
}

/// The commands (their doc comments are their `--help`).
#[allow(missing_docs)]
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Agent-steps per second of the runtime (observations, batched ONNX inference, motion) on a
    /// recorded window, beside the trainer's simulator core driven by the same network, one thread.
    Bench {
        #[command(flatten)]
        inputs: Inputs,
        /// How many times each world drives the window.
        #[arg(long, default_value_t = 3)]
        repeat: usize,
    },
    /// Drive every vehicle of a recorded window with the policy, as `vibe-train rollout` does
    /// (vehicles enter at their first row, others are replayed, a vehicle leaves after its last row
    /// or at its goal), and write the simulated trajectories in rollout's columns.
    Rollout {
        #[command(flatten)]
        inputs: Inputs,
        /// Keep a vehicle that reaches its goal early driving until its last recorded row.
        #[arg(long)]
        stay_at_goal: bool,
        /// A rollout of the same window to follow (e.g. `vibe-train rollout`'s CSV): before every
        /// step each driven vehicle is put at that rollout's state, and the distance from where
        /// the policy's step takes it to where the rollout has it next is reported (the same
        /// observation, action and motion, without the closed loop's amplification).
        #[arg(long)]
        follow: Option<PathBuf>,
        /// ONNX Runtime intra-op threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Where to write the rollout CSV.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Run a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Bench { inputs: Inputs { policy, scene, window }, repeat } => {
            let mut rt = crate::Runtime::load_with_threads(&policy, &scene, 1)?;
            let rec = std::sync::Arc::new(crate::window::read_window(&window, &rt)?);
            // once each first (warm caches, ONNX Runtime's first-run allocations)
            crate::bench::runtime(&mut rt, &rec, 1)?;
            crate::bench::recording_world(&mut rt, &rec, 1)?;
            let env = crate::bench::recording_world(&mut rt, &rec, repeat)?;
            let ours = crate::bench::runtime(&mut rt, &rec, repeat)?;
            vibe_shared::outln!(
                "{} ({} frames, {} repeats), one thread, ONNX Runtime {}:\n",
                window.display(),
                rec.frames(),
                repeat,
                vibe_ort::ORT_VERSION
            )?;
            vibe_shared::out!("{}", crate::bench::table(&ours, &env))?;
            Ok(())
        }
        Command::Rollout { inputs: Inputs { policy, scene, window }, stay_at_goal, follow, threads, out } => {
            let started = std::time::Instant::now();
            let mut rt = crate::Runtime::load_with_threads(&policy, &scene, threads)?;
            let rec = crate::window::read_window(&window, &rt)?;
            let reference = match &follow {
                Some(path) => {
                    let table = vibe_shared::formats::trajectory::read_trajectories(path)?;
                    let points: Vec<_> = table.points().copied().collect();
                    Some(crate::window::reference(&points))
                }
                None => None,
            };
            let rolled = crate::window::drive_following(&mut rt, &rec, !stay_at_goal, reference.as_ref())?;
            if let Some(path) = &follow {
                let mut e = rolled.step_error_m.clone();
                e.sort_by(f64::total_cmp);
                let q = |p: f64| e.get(((e.len().max(1) - 1) as f64 * p).round() as usize).copied().unwrap_or(f64::NAN);
                vibe_shared::outln!(
                    "following {}: one-step position error over {} steps: median {:.1e} m, p99 {:.1e} m, max {:.1e} m; {} steps above 1e-4 m",
                    path.display(),
                    e.len(),
                    q(0.5),
                    q(0.99),
                    q(1.0),
                    e.iter().filter(|&&v| v > 1e-4).count()
                )?;
            }
            let label = format!("vibe-policy:{}", rt.sidecar().algorithm);
            crate::window::write(&out, &rolled, &label)?;
            let controlled = rolled.controlled.iter().filter(|&&c| c).count();
            vibe_shared::outln!(
                "{}: {} frames from {}, {} vehicles driven ({} agent-steps) in {:.2} s; wrote {}",
                window.display(),
                rec.frames(),
                rec.first_frame,
                rolled.driven,
                controlled,
                started.elapsed().as_secs_f64(),
                out.display()
            )?;
            Ok(())
        }
    }
}
