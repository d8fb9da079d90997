//! `--executor local`: a pool of worker threads on this machine, each running a step as `vibe-train
//! batch step` does under Slurm (the same [`super::step::run`], in this process: one
//! process start less per step), started as soon as its upstream steps are done. A failed step
//! stops only what needs it; everything else goes on.

use std::collections::HashMap;
use std::path::Path;
use std::sync::{mpsc, Arc};

use anyhow::{Context, Result};

use super::graph::Graph;
use super::step::{self, Log};
use super::store::{self, State};

/// What a local run did.
#[derive(Debug, Default)]
pub struct LocalSummary {
    /// Done before this run (skipped).
    pub cached: usize,
    /// Ran and finished.
    pub ran: usize,
    /// Failed (ids).
    pub failed: Vec<String>,
    /// Not started because an upstream step failed (ids).
    pub blocked: Vec<String>,
}

/// The log file of a step.
pub fn log_path(out: &Path, id: &str) -> std::path::PathBuf {
    out.join("logs").join(format!("{}.log", id.replace('/', "__")))
}

/// Workers for `jobs` (0: one per core).
pub fn workers(jobs: usize) -> usize {
    if jobs > 0 {
        jobs
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }
}

/// Run every step of `graph` that is not done, `jobs` at once.
pub fn run(graph: &Graph, jobs: usize, show_progress: bool) -> Result<LocalSummary> {
    let shared = Arc::new(graph.clone());
    let n = graph.steps.len();
    let index: HashMap<&str, usize> = graph.steps.iter().enumerate().map(|(i, s)| (s.id.as_str(), i)).collect();
    let deps: Vec<Vec<usize>> =
        graph.steps.iter().map(|s| s.deps.iter().filter_map(|d| index.get(d.as_str()).copied()).collect()).collect();
    #[derive(Clone, Copy, PartialEq)]
    enum S {
        Waiting,
        Running,
        Done,
        Failed,
        Blocked,
    }
    let mut st = vec![S::Waiting; n];
    let mut summary = LocalSummary::default();
    for (i, step) in graph.steps.iter().enumerate() {
        match store::state(step, &store::pid_alive) {
            State::Done(_) => {
                st[i] = S::Done;
                summary.cached += 1;
            }
            State::Running(r) => anyhow::bail!(
                "{} is running already (pid {} on {}, started by another batch run); wait for it or stop it",
                step.id,
                r.pid,
                r.host
            ),
            _ => {}
        }
    }
    let todo = n - summary.cached;
    let bar = crate::cli::progress_bar(show_progress, todo as u64, "steps", "batch");
    std::fs::create_dir_all(graph.out.join("logs"))
        .with_context(|| format!("creating {}/logs", graph.out.display()))?;
    let (tx, rx) = mpsc::channel::<(usize, bool)>();
    let max = workers(jobs);
    let mut running = 0usize;
    loop {
        // block what cannot run any more, start what can
        for i in 0..n {
            if st[i] == S::Waiting && deps[i].iter().any(|&d| matches!(st[d], S::Failed | S::Blocked)) {
                st[i] = S::Blocked;
                summary.blocked.push(graph.steps[i].id.clone());
                bar.inc(1);
            }
        }
        for i in 0..n {
            if running >= max {
                break;
            }
            if st[i] != S::Waiting || !deps[i].iter().all(|&d| st[d] == S::Done) {
                continue;
            }
            let step = &graph.steps[i];
            let log = log_path(&graph.out, &step.id);
            let file = std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
            let (g, id, tx) = (Arc::clone(&shared), step.id.clone(), tx.clone());
            std::thread::spawn(move || {
                let mut log = Log::File(file);
                let ok = match step::run(&g, &id, &mut log) {
                    Ok(_) => true,
                    Err(e) => {
                        if let Log::File(f) = &mut log {
                            use std::io::Write;
                            let _ = writeln!(f, "error: {e:#}");
                        }
                        false
                    }
                };
                let _ = tx.send((i, ok));
            });
            st[i] = S::Running;
            running += 1;
            bar.set_message(step.id.clone());
        }
        if running == 0 {
            break;
        }
        let (i, ok) = rx.recv().context("a worker thread went away")?;
        running -= 1;
        bar.inc(1);
        if ok {
            st[i] = S::Done;
            summary.ran += 1;
        } else {
            st[i] = S::Failed;
            summary.failed.push(graph.steps[i].id.clone());
            bar.println(format!(
                "batch: {} failed; its log: {}",
                graph.steps[i].id,
                log_path(&graph.out, &graph.steps[i].id).display()
            ));
        }
    }
    bar.finish_and_clear();
    Ok(summary)
}
