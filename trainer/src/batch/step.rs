//! Running one step (`vibe-train batch step`): what both executors call, so a step does the
//! same on this machine and in a Slurm job.
//!
//! A step that is done (its `done.json` names its key) is skipped. Otherwise its upstream steps
//! must be done; its folder is emptied (a training run's is kept: it resumes from its checkpoint);
//! `running.json` is written, the `vibe-train` command runs with one torch / OpenMP thread, and
//! `done.json` (or `failed.json`) is written at the end. Publish copies the exported policy to
//! `scenes/<name>/` and records the files trained on.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};

use super::graph::{Graph, Kind, Step};
use super::store::{self, Done, Failed, Ingested, Running, State};

/// How a step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// It was done already.
    Skipped,
    /// It ran and finished.
    Ran,
}

/// The Slurm job id of this process, if it runs in one (`123` or `123_4` in an array).
pub fn slurm_job() -> Option<String> {
    let id = std::env::var("SLURM_JOB_ID").ok()?;
    match (std::env::var("SLURM_ARRAY_JOB_ID"), std::env::var("SLURM_ARRAY_TASK_ID")) {
        (Ok(a), Ok(t)) => Some(format!("{a}_{t}")),
        _ => Some(id),
    }
}

/// Where a step's messages and its command's output go: this process's standard streams
/// (`batch step`, a Slurm job's log) or a log file (the local executor's workers).
pub enum Log {
    Inherit,
    File(std::fs::File),
}

impl Log {
    /// One line: a message (standard output when inherited) or the command's error stream
    /// (standard error when inherited).
    fn line(&mut self, text: &str, error: bool) {
        use std::io::Write;
        match self {
            Self::Inherit if error => eprintln!("{text}"),
            Self::Inherit => println!("{text}"),
            Self::File(f) => {
                let _ = writeln!(f, "{text}");
            }
        }
    }

    fn stdout(&self) -> Result<std::process::Stdio> {
        Ok(match self {
            Self::Inherit => std::process::Stdio::inherit(),
            Self::File(f) => f.try_clone().context("duplicating the log file")?.into(),
        })
    }
}

/// Run the step `id` of `graph`, its messages and its command's output to `log`.
pub fn run(graph: &Graph, id: &str, log: &mut Log) -> Result<Outcome> {
    let step = graph.step(id).with_context(|| format!("no step {id} in the graph of {}", graph.plan.display()))?;
    if let State::Done(_) = store::state(step, &|_| false) {
        log.line(&format!("{id}: done already ({})", step.dir.display()), false);
        return Ok(Outcome::Skipped);
    }
    if vibe_shared::files::stamp(&graph.binary).ok() != Some(graph.binary_stamp) {
        bail!(
            "{id}: {} changed since this run's plan was made (its keys name the old binary); run `vibe-train batch run` again",
            graph.binary.display()
        );
    }
    for d in &step.deps {
        let up = graph.step(d).with_context(|| format!("{id}: its upstream step {d} is not in the graph"))?;
        if !matches!(store::state(up, &|_| false), State::Done(_)) {
            bail!("{id}: its upstream step {d} is not done ({})", up.dir.display());
        }
    }
    let job = slurm_job();
    let started = store::now();
    // a training run with a checkpoint (whole, or a swap a kill left half done) resumes from it
    let saved = if step.resumable { crate::learn::checkpoint::find(&step.dir.join("checkpoint")) } else { None };
    let resume = saved.is_some();
    let resumed = saved.and_then(|state| {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(state).ok()?).ok()?;
        v["epoch"].as_u64()
    });
    if !step.resumable && step.kind != Kind::Publish && step.dir.exists() {
        // a rerun after a failure starts clean: nothing half written passes for output
        std::fs::remove_dir_all(&step.dir).with_context(|| format!("removing {}", step.dir.display()))?;
    }
    std::fs::create_dir_all(&step.dir).with_context(|| format!("creating {}", step.dir.display()))?;
    store::remove_marker(step, "failed.json");
    let running = Running {
        id: id.to_owned(),
        key: step.key.clone(),
        started,
        host: store::host(),
        pid: std::process::id(),
        job: job.clone(),
    };
    store::write_marker(step, "running.json", &running)?;
    let t0 = Instant::now();
    let result = if step.kind == Kind::Publish { publish(graph, step, log) } else { command(graph, step, resume, log) };
    store::remove_marker(step, "running.json");
    match result {
        Ok(()) => {
            let done = Done {
                id: id.to_owned(),
                key: step.key.clone(),
                started,
                finished: store::now(),
                seconds: t0.elapsed().as_secs_f64(),
                host: store::host(),
                job,
                resumed_from_epoch: resumed,
            };
            store::write_marker(step, "done.json", &done)?;
            Ok(Outcome::Ran)
        }
        Err(e) => {
            let failed = Failed {
                id: id.to_owned(),
                key: step.key.clone(),
                finished: store::now(),
                host: store::host(),
                job,
                error: format!("{e:#}"),
            };
            store::write_marker(step, "failed.json", &failed)?;
            Err(e)
        }
    }
}

fn command(graph: &Graph, step: &Step, resume: bool, log: &mut Log) -> Result<()> {
    let mut argv = step.argv.clone();
    if resume {
        argv.push("--resume".into());
        log.line(&format!("{}: resuming from the checkpoint in {}", step.id, step.dir.display()), false);
    }
    log.line(&format!("{}: {} {}", step.id, graph.binary.display(), shell_words(&argv)), false);
    let mut child = Command::new(&graph.binary)
        .args(&argv)
        .env("OMP_NUM_THREADS", "1")
        .env("MKL_NUM_THREADS", "1")
        .stdout(log.stdout()?)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .with_context(|| format!("{}: cannot start {}", step.id, graph.binary.display()))?;
    // the command's errors go to the log as they come, and its last error line into failed.json
    let mut last_error = None;
    if let Some(err) = child.stderr.take() {
        use std::io::BufRead;
        for line in std::io::BufReader::new(err).lines().map_while(|l| l.ok()) {
            log.line(&line, true);
            if line.starts_with("error") {
                last_error = Some(line);
            }
        }
    }
    let status = child.wait().with_context(|| format!("{}: waiting for {}", step.id, graph.binary.display()))?;
    if !status.success() {
        let what = argv.first().map_or("", |s| s.as_str());
        match last_error {
            Some(e) => bail!("`vibe-train {what}` failed ({status}): {e}"),
            None => bail!("`vibe-train {what}` failed ({status})"),
        }
    }
    Ok(())
}

/// Arguments quoted for a shell, for logs and scripts.
pub fn shell_words(argv: &[String]) -> String {
    argv.iter().map(|a| quote(a)).collect::<Vec<_>>().join(" ")
}

/// One argument quoted for a POSIX shell.
pub fn quote(a: &str) -> String {
    if !a.is_empty() && a.chars().all(|c| c.is_ascii_alphanumeric() || "-_./:=,@+%".contains(c)) {
        a.to_owned()
    } else {
        format!("'{}'", a.replace('\'', "'\\''"))
    }
}

fn copy(from: &Path, to: &Path) -> Result<()> {
    let bytes = std::fs::read(from).with_context(|| format!("reading {}", from.display()))?;
    vibe_shared::output::write_atomic(to, &bytes)?;
    Ok(())
}

fn publish(graph: &Graph, step: &Step, log: &mut Log) -> Result<()> {
    let dep = |k: Kind| {
        step.deps
            .iter()
            .filter_map(|d| graph.step(d))
            .find(|s| s.kind == k)
            .with_context(|| format!("{}: no {} step upstream", step.id, k.name()))
    };
    let export = dep(Kind::Export)?;
    copy(&export.dir.join("policy.onnx"), &step.dir.join("policy.onnx"))?;
    copy(&export.dir.join("policy.json"), &step.dir.join("policy.json"))?;
    let latest = serde_json::json!({
        "scene": step.scene,
        "published": store::now(),
        "policy": step.dir.join("policy.onnx"),
        "export": export.dir,
        "report": dep(Kind::Report)?.dir.join("report.html"),
        "eval_test": dep(Kind::EvalTest)?.dir.join("eval.md"),
        "eval_validation": dep(Kind::EvalValidation)?.dir.join("eval.md"),
        "runs": graph.steps.iter().filter(|s| s.scene == step.scene && s.kind == Kind::Train)
            .map(|s| serde_json::json!({"id": s.id, "dir": s.dir})).collect::<Vec<_>>(),
    });
    vibe_shared::output::write_atomic(
        &step.dir.join("latest.json"),
        serde_json::to_string_pretty(&latest)?.as_bytes(),
    )?;
    // last: the files now count as trained on
    let mut ingested = Ingested::read(&step.dir)?;
    for (f, h) in graph.inputs.get(&step.scene).into_iter().flatten() {
        ingested.files.insert(f.clone(), h.clone());
    }
    vibe_shared::output::write_atomic(
        &step.dir.join("ingested.json"),
        serde_json::to_string_pretty(&ingested)?.as_bytes(),
    )?;
    log.line(&format!("{}: published {}", step.id, step.dir.join("policy.onnx").display()), false);
    Ok(())
}
