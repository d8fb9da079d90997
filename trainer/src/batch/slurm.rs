//! `--executor slurm`: every step that is not done becomes an `sbatch` job running
//! `vibe-train batch step`, chained with `--dependency=afterok:…` (an array task's dependants wait
//! for that task only); the seeds of one scene's algorithm are one job array. Jobs whose upstream
//! failed are cancelled by Slurm (`--kill-on-invalid-dep=yes`). A last job (`afterany`) writes
//! the summary. The binary, the plan's files and the output folder must be on a file system the
//! nodes share.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

use super::graph::{Graph, Kind, Step};
use super::plan::SlurmPlan;
use super::step::quote;
use super::store::{self, State};

/// One submitted job.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Submitted {
    /// Slurm's job id (of the array, for an array).
    pub job: String,
    /// The steps it runs (an array's, by task index).
    pub steps: Vec<String>,
    /// A job array (its tasks are `JOB_T`).
    #[serde(default)]
    pub array: bool,
    pub script: PathBuf,
}

/// Job ids Slurm still has pending or running (array tasks as `JOB_TASK`); `None` when `squeue`
/// cannot be asked.
pub fn active_jobs() -> Option<HashSet<String>> {
    let out = Command::new("squeue")
        .args(["-h", "-r", "-o", "%i", "-t", "PENDING,RUNNING,CONFIGURING,COMPLETING,SUSPENDED,REQUEUED,RESIZING"])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    Some(String::from_utf8_lossy(&out.stdout).lines().map(|l| l.trim().to_owned()).filter(|l| !l.is_empty()).collect())
}

/// Whether a running record's job (or, without one, its process) is still alive, given the
/// jobs Slurm has (`None`: Slurm cannot be asked, so a job counts as alive).
fn alive_in(jobs: &Option<HashSet<String>>, r: &store::Running) -> bool {
    match (&r.job, jobs) {
        (Some(j), Some(active)) => active.contains(j),
        (Some(_), None) => true,
        (None, _) => store::pid_alive(r),
    }
}

/// Whether a running record's step still runs: its Slurm job is queued (one `squeue` call, now)
/// or its process lives.
pub fn liveness() -> impl Fn(&store::Running) -> bool {
    let jobs = active_jobs();
    move |r| alive_in(&jobs, r)
}

fn label(step: &Step) -> String {
    step.id.replace('/', "-")
}

fn group_label(step: &Step) -> String {
    match step.algo {
        Some(a) if step.kind == Kind::Train => format!("{}-train-{}", step.scene, a.name()),
        _ => label(step),
    }
}

fn sbatch(args: &[String], script: &Path) -> Result<String> {
    let out = Command::new("sbatch")
        .args(args)
        .arg(script)
        .output()
        .context("cannot run sbatch (is Slurm installed and SLURM_CONF set?)")?;
    if !out.status.success() {
        bail!("sbatch {} failed: {}", script.display(), String::from_utf8_lossy(&out.stderr).trim());
    }
    // --parsable: "JOBID" or "JOBID;CLUSTER"
    let text = String::from_utf8_lossy(&out.stdout);
    let id = text.trim().split(';').next().unwrap_or("").to_owned();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        bail!("sbatch {} printed no job id: {text:?}", script.display());
    }
    Ok(id)
}

fn resources(plan: &SlurmPlan, train: bool) -> Vec<String> {
    let mut a = vec![
        format!("--cpus-per-task={}", plan.cpus_per_task),
        format!("--mem={}", plan.mem),
        format!("--time={}", if train { &plan.time_train } else { &plan.time_other }),
        "--kill-on-invalid-dep=yes".into(),
    ];
    if let Some(p) = &plan.partition {
        a.push(format!("--partition={p}"));
    }
    if let Some(acc) = &plan.account {
        a.push(format!("--account={acc}"));
    }
    a.extend(plan.extra_args.iter().cloned());
    a
}

/// Submit every step of `graph` (written at `graph_path`) that is not done, running or queued
/// from an earlier submission; returns the jobs to wait for (this submission's and those).
pub fn submit(graph: &Graph, graph_path: &Path, plan: &SlurmPlan) -> Result<Vec<Submitted>> {
    let jobs = active_jobs();
    let alive = |r: &store::Running| alive_in(&jobs, r);
    let scripts = graph.out.join("batch").join("slurm");
    let logs = graph.out.join("logs").join("slurm");
    for d in [&scripts, &logs] {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    // step id → what its dependants wait for ("J" or "J_T"); done steps need no waiting
    let mut wait_for: HashMap<String, String> = HashMap::new();
    // jobs of an earlier submission that Slurm still has (pending ones have no running record)
    let record = graph.out.join("batch").join("slurm-jobs.json");
    let earlier: Vec<Submitted> =
        std::fs::read_to_string(&record).ok().and_then(|t| serde_json::from_str(&t).ok()).unwrap_or_default();
    let mut queued: HashMap<String, String> = HashMap::new();
    for sub in &earlier {
        for (t, id) in sub.steps.iter().enumerate() {
            let job = if sub.array { format!("{}_{t}", sub.job) } else { sub.job.clone() };
            if jobs.as_ref().is_some_and(|a| a.contains(&job)) {
                queued.insert(id.clone(), job);
            }
        }
    }
    let mut todo: Vec<&Step> = vec![];
    for s in &graph.steps {
        match store::state(s, &alive) {
            State::Done(_) => {}
            State::Running(r) => {
                wait_for.insert(s.id.clone(), r.job.clone().unwrap_or_default());
            }
            _ if queued.contains_key(&s.id) => {
                println!("batch: {} is queued already as job {}", s.id, queued[&s.id]);
                wait_for.insert(s.id.clone(), queued[&s.id].clone());
            }
            _ => todo.push(s),
        }
    }
    let mut submitted = vec![];
    let mut i = 0;
    while i < todo.len() {
        // one job, or one array of a scene's training runs of one algorithm
        let g = group_label(todo[i]);
        let mut j = i + 1;
        while todo[i].kind == Kind::Train && j < todo.len() && group_label(todo[j]) == g {
            j += 1;
        }
        let group = &todo[i..j];
        let mut after: Vec<String> = vec![];
        for s in group {
            for d in &s.deps {
                if let Some(w) = wait_for.get(d) {
                    if !w.is_empty() && !after.contains(w) {
                        after.push(w.clone());
                    }
                }
            }
        }
        let script = scripts.join(format!("{g}.sh"));
        let ids: Vec<String> = group.iter().map(|s| quote(&s.id)).collect();
        let body = format!(
            "#!/bin/bash\n# vibe-train batch: {g}\nset -euo pipefail\nids=({})\nexec {} batch step --graph {} --step \"${{ids[${{SLURM_ARRAY_TASK_ID:-0}}]}}\"\n",
            ids.join(" "),
            quote(&graph.binary.to_string_lossy()),
            quote(&graph_path.to_string_lossy()),
        );
        vibe_shared::output::write_atomic(&script, body.as_bytes())?;
        let array = group.len() > 1 || group[0].kind == Kind::Train;
        let mut args = vec![
            "--parsable".to_owned(),
            format!("--job-name=vibe-{g}"),
            format!("--chdir={}", graph.out.display()),
            if array {
                format!("--output={}/{g}-%A_%a.log", logs.display())
            } else {
                format!("--output={}/{g}-%j.log", logs.display())
            },
        ];
        if array {
            args.push(format!("--array=0-{}", group.len() - 1));
        }
        args.extend(resources(plan, group[0].kind == Kind::Train));
        if !after.is_empty() {
            args.push(format!("--dependency=afterok:{}", after.join(":")));
        }
        let job = sbatch(&args, &script)?;
        for (t, s) in group.iter().enumerate() {
            wait_for.insert(s.id.clone(), if array { format!("{job}_{t}") } else { job.clone() });
        }
        println!(
            "batch: submitted {g} as job {job}{}",
            if array { format!(" (array of {})", group.len()) } else { String::new() }
        );
        submitted.push(Submitted { job, steps: group.iter().map(|s| s.id.clone()).collect(), array, script });
        i = j;
    }
    if !submitted.is_empty() {
        // the summary, whatever happened to the others
        let script = scripts.join("index.sh");
        let body = format!(
            "#!/bin/bash\nexec {} batch index --graph {}\n",
            quote(&graph.binary.to_string_lossy()),
            quote(&graph_path.to_string_lossy())
        );
        vibe_shared::output::write_atomic(&script, body.as_bytes())?;
        let all: Vec<&str> = submitted.iter().map(|s| s.job.as_str()).collect();
        let mut args = vec![
            "--parsable".to_owned(),
            "--job-name=vibe-index".into(),
            format!("--chdir={}", graph.out.display()),
            format!("--output={}/index-%j.log", logs.display()),
            format!("--dependency=afterany:{}", all.join(":")),
        ];
        args.extend(resources(plan, false).into_iter().filter(|a| !a.starts_with("--kill-on-invalid-dep")));
        let job = sbatch(&args, &script)?;
        submitted.push(Submitted { job, steps: vec![], array: false, script });
    }
    // what is still queued from before stays on record beside this submission
    let mut all = earlier;
    all.retain(|sub| sub.steps.iter().any(|id| queued.contains_key(id)));
    all.extend(submitted.iter().cloned());
    vibe_shared::output::write_atomic(&record, serde_json::to_string_pretty(&all)?.as_bytes())?;
    println!("batch: {} Slurm jobs submitted, {} queued from before", submitted.len(), all.len() - submitted.len());
    Ok(all)
}

/// Wait until none of `submitted` is pending or running (at most `timeout`).
pub fn wait(submitted: &[Submitted], timeout: Option<Duration>) -> Result<()> {
    let ours: HashSet<&str> = submitted.iter().map(|s| s.job.as_str()).collect();
    let t0 = Instant::now();
    loop {
        let active = active_jobs().context("squeue does not answer")?;
        let left = active.iter().filter(|j| ours.contains(j.split('_').next().unwrap_or(""))).count();
        if left == 0 {
            return Ok(());
        }
        if timeout.is_some_and(|t| t0.elapsed() > t) {
            bail!("{left} Slurm jobs still pending or running after {:?}", t0.elapsed());
        }
        std::thread::sleep(Duration::from_millis(500));
    }
}
