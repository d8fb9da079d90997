//! Process mode: each stage as its own process (`vibe-edge stage NAME --config F`), started and
//! watched by `vibe-edge run --processes`.
//!
//! Policy: a stage that exits with status 0 has finished its stream and is not restarted; one
//! that dies (non-zero status or a signal, `kill -9` included) is restarted after a back-off of
//! 0.25 s doubling to 8 s, reset once it has run for 30 s. The restarted stage's node cleans up
//! the dead node's iceoryx2 resources before it opens the services again
//! ([`crate::pipeline::stages::node`]), so it reconnects to the living stages. On SIGINT /
//! SIGTERM the supervisor passes SIGTERM on to every stage, waits up to 10 s, then kills.
//!
//! When a stage finishes (status 0) the supervisor sends SIGUSR1 to the next stage: "your
//! upstream is done", so a stage restarted after the end marker was sent still ends once its
//! queue is empty; a stage restarted after its upstream finished gets `--upstream-done`.
//!
//! The supervisor prints one line per (re)start on stderr, `supervisor: <stage> started, pid
//! <N>`, which the fault tests read.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::pipeline::stages::Stage;
use crate::pipeline::RunReport;
use crate::telemetry::{Metrics, StageState};

/// First restart delay.
pub const FIRST_BACKOFF: Duration = Duration::from_millis(250);
/// Longest restart delay.
pub const MAX_BACKOFF: Duration = Duration::from_secs(8);
/// A stage that ran this long before dying starts again from the first delay.
pub const STABLE_AFTER: Duration = Duration::from_secs(30);

/// The restart delay after `failures` consecutive deaths (1-based).
pub fn backoff(failures: u32) -> Duration {
    let factor = 1u32.checked_shl(failures.saturating_sub(1).min(16)).unwrap_or(u32::MAX);
    FIRST_BACKOFF.saturating_mul(factor).min(MAX_BACKOFF)
}

struct Slot {
    stage: Stage,
    child: Option<Child>,
    started: Instant,
    failures: u32,
    restart_at: Option<Instant>,
    finished: bool,
    restarts: u64,
}

fn spawn(stage: Stage, config: &Path, realtime: bool, upstream_done: bool) -> anyhow::Result<Child> {
    let exe = std::env::current_exe().map_err(|e| anyhow::anyhow!("cannot find this executable: {e}"))?;
    let mut cmd = Command::new(exe);
    cmd.arg("stage").arg(stage.name()).arg("--config").arg(config).stdin(Stdio::null());
    if realtime {
        cmd.arg("--realtime");
    }
    if upstream_done {
        cmd.arg("--upstream-done");
    }
    let child = cmd.spawn().map_err(|e| anyhow::anyhow!("cannot start the {} stage: {e}", stage.name()))?;
    eprintln!("supervisor: {} started, pid {}", stage.name(), child.id());
    Ok(child)
}

fn signal(child: &Child, sig: i32) {
    if let Ok(pid) = i32::try_from(child.id()) {
        // SAFETY: kill(2) on a child we started and have not reaped.
        unsafe {
            libc::kill(pid, sig);
        }
    }
}

/// Restart counts per stage, as [`Stage::ALL`].
pub type Restarts = [u64; 4];

/// Runs the four stages as processes until every one has finished (or `stop` is set), telling
/// the service manager how they are through `notifier` (when systemd started the run).
pub fn run_processes(
    config: &crate::config::Loaded,
    realtime: bool,
    metrics: Arc<Metrics>,
    stop: Arc<AtomicBool>,
    mut notifier: Option<&mut crate::service::Notifier>,
) -> anyhow::Result<(RunReport, Restarts)> {
    crate::pipeline::preflight(config)?;
    let started = Instant::now();
    let path = config.path.clone();
    // The supervisor's node: its signal handling sees SIGINT / SIGTERM, and it cleans up the
    // iceoryx2 resources of a stage that died before the stage is started again.
    let node = crate::pipeline::stages::node("supervisor")?;
    let mut slots: Vec<Slot> = Vec::new();
    // consumers first
    for &stage in Stage::ALL.iter().rev() {
        let child = spawn(stage, &path, realtime, false)?;
        metrics.set_state(stage as usize, StageState::Running);
        slots.push(Slot {
            stage,
            child: Some(child),
            started: Instant::now(),
            failures: 0,
            restart_at: None,
            finished: false,
            restarts: 0,
        });
    }
    let mut stopping: Option<Instant> = None;
    loop {
        if stop.load(Ordering::Relaxed) && stopping.is_none() {
            stopping = Some(Instant::now());
            for c in slots.iter().filter_map(|s| s.child.as_ref()) {
                signal(c, libc::SIGTERM);
            }
        }
        let mut just_finished = Vec::new();
        for s in &mut slots {
            let Some(child) = s.child.as_mut() else { continue };
            let Ok(Some(status)) = child.try_wait() else { continue };
            s.child = None;
            if status.success() || stopping.is_some() {
                s.finished = true;
                metrics.set_state(s.stage as usize, StageState::Finished);
                just_finished.push(s.stage);
                continue;
            }
            if s.started.elapsed() > STABLE_AFTER {
                s.failures = 0;
            }
            s.failures += 1;
            let delay = backoff(s.failures);
            tracing::warn!(stage = s.stage.name(), %status, delay_ms = delay.as_millis() as u64, "stage died; restarting");
            eprintln!("supervisor: {} died ({status}); restart in {} ms", s.stage.name(), delay.as_millis());
            metrics.set_state(s.stage as usize, StageState::Failed);
            s.restart_at = Some(Instant::now() + delay);
            let cleaned = node.try_cleanup_dead_nodes();
            tracing::info!(cleaned = cleaned.cleanups, failed = cleaned.failed_cleanups, "dead-node cleanup");
        }
        // tell the next stage that its upstream is done (it ends once its queue is empty)
        for done in just_finished {
            let next = Stage::ALL.get(done as usize + 1).copied();
            if let Some(c) = slots.iter().find(|s| Some(s.stage) == next).and_then(|s| s.child.as_ref()) {
                signal(c, libc::SIGUSR1);
            }
        }
        // slots are in reverse pipeline order: the upstream of slot i is slot i + 1
        let finished: Vec<bool> = slots.iter().map(|s| s.finished).collect();
        for (i, s) in slots.iter_mut().enumerate() {
            if s.restart_at.is_some_and(|t| Instant::now() >= t) && stopping.is_none() {
                s.restart_at = None;
                let upstream_done = finished.get(i + 1).copied().unwrap_or(false);
                s.child = Some(spawn(s.stage, &path, realtime, upstream_done)?);
                s.started = Instant::now();
                s.restarts += 1;
                Metrics::counter(&metrics.restarts, "stage", s.stage.name()).inc();
                metrics.set_state(s.stage as usize, StageState::Running);
            }
        }
        if let Some(n) = notifier.as_deref_mut() {
            n.tick(&metrics);
        }
        if slots.iter().all(|s| s.finished) {
            break;
        }
        if let Some(t) = stopping {
            if t.elapsed() > Duration::from_secs(10) {
                for c in slots.iter_mut().filter_map(|s| s.child.as_mut()) {
                    let _ = c.kill();
                    let _ = c.wait();
                }
                break;
            }
        }
        if node.wait(Duration::from_millis(20)).is_err() {
            stop.store(true, Ordering::Relaxed);
        }
    }
    let mut restarts = [0; 4];
    for s in &slots {
        restarts[s.stage as usize] = s.restarts;
    }
    let report = RunReport { frames: 0, elapsed: started.elapsed(), summary: String::new(), ended_early: None };
    Ok((report, restarts))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_its_cap() {
        let ms: Vec<u128> = (1..=8).map(|n| backoff(n).as_millis()).collect();
        assert_eq!(ms, vec![250, 500, 1000, 2000, 4000, 8000, 8000, 8000]);
        assert_eq!(backoff(u32::MAX), MAX_BACKOFF);
    }
}
