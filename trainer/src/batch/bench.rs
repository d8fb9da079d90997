//! `vibe-train bench batch`: the batch layer's overhead against the same commands started by
//! hand, and the wall time and CPU use of the executors, on a self-made plan of 2 built-in
//! scenes × 4 algorithms × 3 seeds.
//!
//! Modes, each into a fresh output folder (nothing cached):
//! - `hand`: the graph's commands run one after another by this process, as a person would type
//!   them (no batch layer: no step processes, markers, hashing or publish);
//! - `local:N`: `vibe-train batch run --jobs N`;
//! - `slurm`: `vibe-train batch run --executor slurm --wait` against the cluster of `SLURM_CONF`.
//!
//! CPU use is the machine's busy time (`/proc/stat`) over the mode's wall time: run it on an
//! otherwise idle machine.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};

use super::graph::{self, Kind};
use super::plan::Plan;
use super::store::HashCache;

/// One mode's measurement.
#[derive(Debug, Clone)]
pub struct Row {
    pub mode: String,
    pub wall_s: f64,
    /// Busy CPU seconds of the whole machine.
    pub cpu_s: f64,
    /// Sum of the steps' command times (what a person would have waited for one by one).
    pub steps_s: f64,
    pub steps: usize,
}

/// The machine's busy CPU seconds so far (all cores).
fn busy_cpu_s() -> f64 {
    let text = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let first = text.lines().next().unwrap_or("");
    let v: Vec<f64> = first.split_whitespace().skip(1).filter_map(|x| x.parse().ok()).collect();
    // user nice system idle iowait irq softirq steal
    let busy: f64 = v.iter().enumerate().filter(|(i, _)| *i != 3 && *i != 4).take(8).map(|(_, x)| x).sum();
    // SAFETY: sysconf reads a constant of the C library
    let tck = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    busy / if tck > 0 { tck as f64 } else { 100.0 }
}

/// Write the benchmark's workspace in `dir`: two built-in scenes (traffic seeds 1 and 2,
/// `minutes` each, one hourly file), and `nightly.toml` with 4 algorithms × 3 seeds.
pub fn workspace(dir: &Path, binary: &Path, minutes: f64, epochs: usize, bc_epochs: usize) -> Result<PathBuf> {
    for (scene, seed) in [("a", 1), ("b", 2)] {
        let s = dir.join("scenes").join(scene);
        let st = Command::new(binary)
            .args(["scene", "builtin", "--out"])
            .arg(&s)
            .args(["--minutes", &minutes.to_string(), "--seed", &seed.to_string()])
            .output()
            .with_context(|| format!("cannot start {}", binary.display()))?;
        if !st.status.success() {
            bail!("scene builtin failed: {}", String::from_utf8_lossy(&st.stderr));
        }
        let b = dir.join("boxes").join(scene);
        std::fs::create_dir_all(&b).with_context(|| format!("creating {}", b.display()))?;
        std::fs::rename(s.join("trajectories.csv"), b.join("trajectories-1-h0001.csv"))
            .context("moving the traffic")?;
    }
    let plan = dir.join("nightly.toml");
    let text = format!(
        "out = \"out\"\n\n[[scene]]\nname = \"a\"\nmap = \"scenes/a/scene.geojson\"\ncamera = \"scenes/a/camera.toml\"\ntrajectories = \"boxes/a\"\n\n\
         [[scene]]\nname = \"b\"\nmap = \"scenes/b/scene.geojson\"\ncamera = \"scenes/b/camera.toml\"\ntrajectories = \"boxes/b\"\n\n\
         [train]\nalgorithms = [\"bc\", \"gail\", \"ps-gail\", \"horizon-gail\"]\nseeds = [1, 2, 3]\nepochs = {epochs}\nbc_epochs = {bc_epochs}\n\n\
         [eval]\nmax_snapshots = 3\n\n[slurm]\nmem = \"900M\"\ntime_train = \"01:00:00\"\ntime_other = \"01:00:00\"\n"
    );
    std::fs::write(&plan, text).with_context(|| format!("writing {}", plan.display()))?;
    Ok(plan)
}

fn by_hand(plan: &Plan, out: &Path, binary: &Path) -> Result<(usize, f64)> {
    let mut cache = HashCache::open(out);
    let g = graph::build(plan, out, binary, false, &mut cache)?;
    let mut n = 0;
    let mut total = 0.0;
    for s in g.steps.iter().filter(|s| s.kind != Kind::Publish) {
        std::fs::create_dir_all(&s.dir).with_context(|| format!("creating {}", s.dir.display()))?;
        let t = Instant::now();
        let o = Command::new(binary)
            .args(&s.argv)
            .env("OMP_NUM_THREADS", "1")
            .env("MKL_NUM_THREADS", "1")
            .output()
            .with_context(|| format!("cannot start {}", binary.display()))?;
        if !o.status.success() {
            bail!("{} failed by hand: {}", s.id, String::from_utf8_lossy(&o.stderr));
        }
        total += t.elapsed().as_secs_f64();
        n += 1;
    }
    Ok((n, total))
}

fn step_seconds(out: &Path) -> Result<(usize, f64)> {
    let g = graph::Graph::read(&graph::Graph::path_in(out))?;
    let mut n = 0;
    let mut total = 0.0;
    for s in &g.steps {
        if let super::store::State::Done(d) = super::store::state(s, &|_| false) {
            n += 1;
            total += d.seconds;
        }
    }
    Ok((n, total))
}

/// Run the modes (`hand`, `local:N`, `slurm`) on the plan in `dir` (made by [`workspace`]).
pub fn run(plan_path: &Path, binary: &Path, modes: &[String]) -> Result<Vec<Row>> {
    let plan = Plan::read(plan_path)?;
    let base = plan_path.parent().unwrap_or(Path::new(".")).join("bench-out");
    let mut rows = vec![];
    for mode in modes {
        let out = base.join(mode.replace(':', "-"));
        if out.exists() {
            std::fs::remove_dir_all(&out).with_context(|| format!("removing {}", out.display()))?;
        }
        eprintln!("bench batch: {mode} into {}", out.display());
        let (cpu0, t0) = (busy_cpu_s(), Instant::now());
        let (steps, steps_s) = if mode == "hand" {
            by_hand(&plan, &out, binary)?
        } else {
            let mut c = Command::new(binary);
            c.args(["batch", "run", "--plan"]).arg(plan_path).arg("--out").arg(&out);
            if let Some(j) = mode.strip_prefix("local:") {
                c.args(["--jobs", j]);
            } else if mode == "slurm" {
                c.args(["--executor", "slurm", "--wait"]);
            } else {
                bail!("unknown mode {mode}: hand, local:N or slurm");
            }
            let o = c.output().with_context(|| format!("cannot start {}", binary.display()))?;
            if !o.status.success() {
                bail!("{mode}: {}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
            }
            step_seconds(&out)?
        };
        let wall_s = t0.elapsed().as_secs_f64();
        rows.push(Row { mode: mode.clone(), wall_s, cpu_s: busy_cpu_s() - cpu0, steps_s, steps });
    }
    Ok(rows)
}

/// The Markdown table; overheads against the `hand` row of the same run.
pub fn markdown(rows: &[Row]) -> String {
    let hand = rows.iter().find(|r| r.mode == "hand").map(|r| r.wall_s);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
    let mut t = String::from(
        "| mode | steps | wall (s) | Σ step commands (s) | batch layer (wall − Σ steps, serial modes) | vs by hand | CPU busy (s) | CPU use |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let serial = r.mode == "hand" || r.mode == "local:1";
        let layer = if serial {
            format!("{:.1} s ({:+.2} %)", r.wall_s - r.steps_s, 100.0 * (r.wall_s - r.steps_s) / r.steps_s)
        } else {
            "–".into()
        };
        let vs = hand.map_or("–".into(), |h| format!("{:.3}×", r.wall_s / h));
        let _ = writeln!(
            t,
            "| {} | {} | {:.1} | {:.1} | {layer} | {vs} | {:.1} | {:.0} % of {cores} cores |",
            r.mode,
            r.steps,
            r.wall_s,
            r.steps_s,
            r.cpu_s,
            100.0 * r.cpu_s / (r.wall_s * cores)
        );
    }
    t
}
