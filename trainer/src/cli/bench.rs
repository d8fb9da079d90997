//! `vibe-train bench`: benchmarks that print a Markdown table.

use clap::Subcommand;

/// `vibe-train bench`'s subcommands.
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// The calibration benchmark: synthetic cameras with known truth, then PETS09-S2L1.
    Calib {
        /// Synthetic scenes per condition.
        #[arg(long, default_value_t = 20)]
        scenes: usize,
        /// Seed of the synthetic scenes.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// PETS09-S2L1 gt.txt (default: the shared data folder's).
        #[arg(long)]
        pets_gt: Option<std::path::PathBuf>,
    },
    /// Simulator throughput: agent-steps per second with full 64-beam observations, on the
    /// built-in roundabout's expert traffic (overlaid runs for more agents).
    Sim {
        /// Controlled agents per scene, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "10,50")]
        agents: Vec<usize>,
        /// Thread counts, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// Environments in the batch (enough that two threads stay balanced).
        #[arg(long, default_value_t = 16)]
        envs: usize,
        /// Steps per environment.
        #[arg(long, default_value_t = 300)]
        steps: usize,
        /// Seed of the expert traffic.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Observations with and/or without the path-ahead block (layout version 4 vs 3),
        /// comma-separated `on`/`off`: its cost, measured in the same run.
        #[arg(long, value_delimiter = ',', default_value = "on,off", value_parser = clap::builder::BoolishValueParser::new())]
        path_ahead: Vec<bool>,
    },
    /// The nightly batch's overhead: a plan of 2 built-in scenes × 4 algorithms × 3 seeds run by
    /// hand (the graph's commands one after another) and through `vibe-train batch run`, each
    /// into a fresh folder; wall time, the batch layer's share and CPU use per mode. Run it on an
    /// idle machine.
    Batch {
        /// Work folder (scenes, plan, one output folder per mode).
        #[arg(long)]
        dir: std::path::PathBuf,
        /// Modes, comma-separated: hand, local:N (N workers), slurm (the cluster of SLURM_CONF).
        #[arg(long, value_delimiter = ',', default_value = "hand,local:1,local:2")]
        modes: Vec<String>,
        /// Minutes of traffic per scene.
        #[arg(long, default_value_t = 3.0)]
        minutes: f64,
        /// Epochs per GAIL / PS-GAIL / Horizon GAIL run.
        #[arg(long, default_value_t = 8)]
        epochs: usize,
        /// Epochs per BC run.
        #[arg(long, default_value_t = 150)]
        bc_epochs: usize,
    },
}

/// Run `vibe-train bench …`: the benchmark's Markdown table on standard output.
pub fn run(c: BenchCommand) -> anyhow::Result<()> {
    match c {
        BenchCommand::Calib { scenes, seed, pets_gt } => {
            let t = crate::calibrate::bench::run(scenes, seed, pets_gt.as_deref())?;
            Ok(vibe_shared::out!("{t}")?)
        }
        BenchCommand::Sim { agents, threads, envs, steps, seed, path_ahead } => {
            let rows = crate::sim::bench::run(&agents, &threads, envs, steps, seed, &path_ahead)?;
            Ok(vibe_shared::out!("{}", crate::sim::bench::markdown(&rows))?)
        }
        BenchCommand::Batch { dir, modes, minutes, epochs, bc_epochs } => {
            use anyhow::Context;
            let binary = std::env::current_exe().context("cannot find this program's path")?;
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            let dir = std::path::absolute(&dir).with_context(|| format!("{}", dir.display()))?;
            let plan = crate::batch::bench::workspace(&dir, &binary, minutes, epochs, bc_epochs)?;
            let rows = crate::batch::bench::run(&plan, &binary, &modes)?;
            Ok(vibe_shared::out!("{}", crate::batch::bench::markdown(&rows))?)
        }
    }
}
