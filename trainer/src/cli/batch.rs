//! `vibe-train batch`: its arguments and commands.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};

use crate::batch::graph::{self, Graph};
use crate::batch::plan::{Plan, EXAMPLE_PLAN};
use crate::batch::store::HashCache;
use crate::batch::{local, slurm, step, summary};

/// Arguments of `vibe-train batch`.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BatchArgs {
    /// Print a commented example plan (nightly.toml) with every key and exit.
    #[arg(long)]
    pub example_plan: bool,
    #[command(subcommand)]
    pub command: Option<BatchCommand>,
}

/// Where the steps run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Executor {
    /// Worker processes on this machine.
    Local,
    /// One sbatch job per step (seeds as job arrays), chained by dependencies.
    Slurm,
}

/// The batch commands.
#[derive(clap::Subcommand, Debug)]
pub enum BatchCommand {
    /// Run the plan: every scene with new trajectory files through prepare → train × algorithms ×
    /// seeds → evaluation → report → export. Steps whose inputs, options and binary did not change
    /// are skipped; a rerun after a failure redoes only what failed (a killed training run resumes
    /// from its checkpoint).
    Run(RunArgs),
    /// Every step's state (done, running, interrupted, failed, pending) in the latest run.
    Status(StatusArgs),
    /// Run one step of a run's graph (what the executors start; not for people).
    #[command(hide = true)]
    Step {
        #[arg(long)]
        graph: PathBuf,
        #[arg(long)]
        step: String,
    },
    /// Write a run's index.html (the last Slurm job does; not for people).
    #[command(hide = true)]
    Index {
        #[arg(long)]
        graph: PathBuf,
    },
}

/// Arguments of `vibe-train batch run`.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// The plan (see `vibe-train batch --example-plan`).
    #[arg(long)]
    pub plan: PathBuf,
    /// Where the steps run.
    #[arg(long, value_enum, default_value_t = Executor::Local)]
    pub executor: Executor,
    /// Output folder instead of the plan's `out`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Local: steps at once (default: the plan's [local] jobs, 0 = one per core).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Train scenes whose files were all trained on already (unchanged steps are still skipped).
    #[arg(long)]
    pub force: bool,
    /// Slurm: wait until every job has left the queue, then write the summary and exit with the
    /// run's outcome.
    #[arg(long)]
    pub wait: bool,
    /// Slurm --wait: give up after this many seconds.
    #[arg(long)]
    pub timeout: Option<u64>,
    /// Print the steps that would run, run nothing.
    #[arg(long)]
    pub dry_run: bool,
}

/// Arguments of `vibe-train batch status`.
#[derive(clap::Args, Debug)]
pub struct StatusArgs {
    /// The plan (its `out` is read) …
    #[arg(long, required_unless_present = "out")]
    pub plan: Option<PathBuf>,
    /// … or the output folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Run `vibe-train batch`.
pub fn run(a: BatchArgs) -> Result<()> {
    match a.command {
        None if a.example_plan => {
            vibe_shared::out!("{EXAMPLE_PLAN}")?;
            Ok(())
        }
        None => bail!("give a command (run, status) or --example-plan; see vibe-train batch --help"),
        Some(BatchCommand::Run(r)) => run_plan(&r),
        Some(BatchCommand::Status(s)) => status(&s),
        Some(BatchCommand::Step { graph, step: id }) => {
            let g = Graph::read(&graph)?;
            step::run(&g, &id, &mut step::Log::Inherit).map(|_| ())
        }
        Some(BatchCommand::Index { graph }) => {
            let g = Graph::read(&graph)?;
            let p = summary::write_index(&g, &slurm::liveness())?;
            println!("batch: summary {}", p.display());
            Ok(())
        }
    }
}

fn run_plan(a: &RunArgs) -> Result<()> {
    let plan = Plan::read(&a.plan)?;
    let out = match &a.out {
        Some(o) => std::path::absolute(o).with_context(|| format!("{}", o.display()))?,
        None => plan.file.out.clone(),
    };
    // one `batch run` per output folder at a time (two would race)
    let _lock = vibe_shared::files::FolderLock::acquire(&out.join("batch"), "lock", "vibe-train batch run")?;
    let binary = std::env::current_exe().context("cannot find this program's path")?;
    let mut cache = HashCache::open(&out);
    let graph = graph::build(&plan, &out, &binary, a.force, &mut cache)?;
    cache.save();
    for s in &graph.skipped {
        println!("batch: scene {} skipped: {}", s.scene, s.reason);
    }
    if a.dry_run {
        print!("{}", summary::status_table(&graph, &slurm::liveness()));
        return Ok(());
    }
    // each run's graph is kept; graph.json is the latest (what status reads)
    let stamp = format!("{}-{}", crate::batch::store::now(), std::process::id());
    let kept = out.join("batch").join("runs").join(format!("{stamp}.json"));
    graph.write(&kept)?;
    let latest = Graph::path_in(&out);
    graph.write(&latest)?;
    if graph.steps.is_empty() {
        summary::write_index(&graph, &crate::batch::store::pid_alive)?;
        println!("batch: nothing to do");
        return Ok(());
    }
    match a.executor {
        Executor::Local => {
            let jobs = a.jobs.unwrap_or(plan.file.local.jobs);
            println!(
                "batch: {} steps, {} workers, logs in {}",
                graph.steps.len(),
                local::workers(jobs),
                out.join("logs").display()
            );
            let t0 = std::time::Instant::now();
            let s = local::run(&graph, jobs, std::io::IsTerminal::is_terminal(&std::io::stderr()))?;
            let index = summary::write_index(&graph, &crate::batch::store::pid_alive)?;
            println!(
                "batch: {} ran, {} done before, {} failed, {} not started (upstream failed) in {:.1} s; summary {}",
                s.ran,
                s.cached,
                s.failed.len(),
                s.blocked.len(),
                t0.elapsed().as_secs_f64(),
                index.display()
            );
            if !s.failed.is_empty() {
                bail!("failed: {} (logs in {})", s.failed.join(", "), out.join("logs").display());
            }
            Ok(())
        }
        Executor::Slurm => {
            let submitted = slurm::submit(&graph, &kept, &plan.file.slurm)?;
            println!("batch: `vibe-train batch status --out {}` follows them", out.display());
            if !a.wait {
                return Ok(());
            }
            slurm::wait(&submitted, a.timeout.map(Duration::from_secs))?;
            let alive = slurm::liveness();
            let index = summary::write_index(&graph, &alive)?;
            let bad: Vec<String> = summary::states(&graph, &alive)
                .into_iter()
                .filter(|(_, st)| !matches!(st, crate::batch::store::State::Done(_)))
                .map(|(id, st)| format!("{id} ({})", st.word()))
                .collect();
            println!("batch: Slurm jobs finished; summary {}", index.display());
            if !bad.is_empty() {
                bail!("not done: {} (logs in {})", bad.join(", "), out.join("logs").join("slurm").display());
            }
            Ok(())
        }
    }
}

fn status(a: &StatusArgs) -> Result<()> {
    let out = match (&a.out, &a.plan) {
        (Some(o), _) => o.clone(),
        (None, Some(p)) => Plan::read(p)?.file.out,
        (None, None) => bail!("--plan or --out"),
    };
    let path = Graph::path_in(&out);
    if !path.exists() {
        bail!("{}: no batch run yet (no {})", out.display(), path.display());
    }
    let g = Graph::read(&path)?;
    vibe_shared::out!("{}", summary::status_table(&g, &slurm::liveness()))?;
    Ok(())
}
