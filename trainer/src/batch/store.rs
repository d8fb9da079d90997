//! The batch's records on disk: the hash cache, the per-step markers (`.vibe-step/` in each step's
//! folder: `done.json`, `running.json`, `failed.json`) and each scene's record of the files it was
//! trained on. Every record is written atomically; a step counts as done only when its
//! `done.json` names its key.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use vibe_shared::files;

use super::graph::Step;

/// SHA-256 of files, remembered by (path, length, modification time) in `batch/hashes.json`, so a
/// nightly run does not read every old hourly file again.
#[derive(Debug, Default, Serialize, Deserialize)]
pub struct HashCache {
    entries: BTreeMap<PathBuf, (u64, u128, String)>,
    #[serde(skip)]
    path: Option<PathBuf>,
}

impl HashCache {
    /// The cache kept in `out/batch/hashes.json` (empty when missing or unreadable).
    pub fn open(out: &Path) -> Self {
        let path = out.join("batch").join("hashes.json");
        let mut c: Self =
            std::fs::read_to_string(&path).ok().and_then(|t| serde_json::from_str(&t).ok()).unwrap_or_default();
        c.path = Some(path);
        c
    }

    /// The file's SHA-256 (hex).
    pub fn sha256(&mut self, file: &Path) -> Result<String> {
        let ctx = || format!("reading {}", file.display());
        let (len, mtime) = files::stamp(file).with_context(ctx)?;
        if let Some((l, t, h)) = self.entries.get(file) {
            if *l == len && *t == mtime && mtime != 0 {
                return Ok(h.clone());
            }
        }
        let (_, h) = files::sha256_file(file).with_context(ctx)?;
        self.entries.insert(file.to_path_buf(), (len, mtime, h.clone()));
        Ok(h)
    }

    /// Save the cache (best effort: it is only a cache).
    pub fn save(&self) {
        if let Some(p) = &self.path {
            if let (Some(d), Ok(text)) = (p.parent(), serde_json::to_string(self)) {
                let _ = std::fs::create_dir_all(d);
                let _ = vibe_shared::output::write_atomic(p, text.as_bytes());
            }
        }
    }
}

/// The files a scene's published policy was trained on (`scenes/<name>/ingested.json`).
#[derive(Debug, Default, Serialize, Deserialize)]
pub struct Ingested {
    /// Path → SHA-256.
    pub files: BTreeMap<PathBuf, String>,
}

impl Ingested {
    /// The record in a scene's folder (empty when there is none yet).
    pub fn read(scene_dir: &Path) -> Result<Self> {
        let p = scene_dir.join("ingested.json");
        match std::fs::read_to_string(&p) {
            Ok(t) => serde_json::from_str(&t).with_context(|| format!("{}: not an ingested-files record", p.display())),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Self::default()),
            Err(e) => Err(e).with_context(|| format!("reading {}", p.display())),
        }
    }

    /// Whether this file, with this content, was trained on.
    pub fn contains(&self, f: &Path, sha: &str) -> bool {
        self.files.get(f).is_some_and(|h| h == sha)
    }
}

/// Where a step's markers live.
pub fn marker_dir(step: &Step) -> PathBuf {
    step.dir.join(".vibe-step")
}

/// A finished step's record.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Done {
    pub id: String,
    pub key: String,
    pub started: u64,
    pub finished: u64,
    pub seconds: f64,
    pub host: String,
    /// Slurm job id, if it ran under Slurm.
    pub job: Option<String>,
    /// Training: resumed from this epoch's checkpoint.
    pub resumed_from_epoch: Option<u64>,
}

/// A running step's record.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Running {
    pub id: String,
    pub key: String,
    pub started: u64,
    pub host: String,
    pub pid: u32,
    pub job: Option<String>,
}

/// A failed step's record.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Failed {
    pub id: String,
    pub key: String,
    pub finished: u64,
    pub host: String,
    pub job: Option<String>,
    pub error: String,
}

/// Seconds since the epoch.
pub fn now() -> u64 {
    std::time::SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

/// This host's name.
pub fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname").map(|s| s.trim().to_owned()).unwrap_or_else(|_| "?".into())
}

fn read_json<T: for<'de> Deserialize<'de>>(p: &Path) -> Option<T> {
    serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()
}

/// Write a marker atomically.
pub fn write_marker<T: Serialize>(step: &Step, name: &str, value: &T) -> Result<()> {
    let d = marker_dir(step);
    std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
    vibe_shared::output::write_atomic(&d.join(name), serde_json::to_string_pretty(value)?.as_bytes())?;
    Ok(())
}

/// Remove a marker (missing is fine).
pub fn remove_marker(step: &Step, name: &str) {
    let _ = std::fs::remove_file(marker_dir(step).join(name));
}

/// What the markers say about a step.
#[derive(Debug, Clone)]
pub enum State {
    Done(Done),
    Running(Running),
    /// A running record whose process is gone (killed, preempted, the node lost).
    Interrupted(Running),
    Failed(Failed),
    /// Never started with this key.
    Pending,
}

impl State {
    /// One word for tables.
    pub fn word(&self) -> &'static str {
        match self {
            Self::Done(_) => "done",
            Self::Running(_) => "running",
            Self::Interrupted(_) => "interrupted",
            Self::Failed(_) => "failed",
            Self::Pending => "pending",
        }
    }
}

/// The step's state. `alive` decides whether a running record's process still runs.
pub fn state(step: &Step, alive: &dyn Fn(&Running) -> bool) -> State {
    let d = marker_dir(step);
    if let Some(done) = read_json::<Done>(&d.join("done.json")) {
        if done.key == step.key {
            return State::Done(done);
        }
    }
    if let Some(r) = read_json::<Running>(&d.join("running.json")) {
        if r.key == step.key {
            return if alive(&r) { State::Running(r) } else { State::Interrupted(r) };
        }
    }
    if let Some(f) = read_json::<Failed>(&d.join("failed.json")) {
        if f.key == step.key {
            return State::Failed(f);
        }
    }
    State::Pending
}

/// Whether a process of this host runs under `pid` (a record from another host counts as alive:
/// only Slurm can tell).
pub fn pid_alive(r: &Running) -> bool {
    if r.host != host() {
        return true;
    }
    // a zombie (exited, not yet reaped) is not running
    match std::fs::read_to_string(format!("/proc/{}/stat", r.pid)) {
        Ok(s) => !s.rsplit_once(')').is_some_and(|(_, rest)| rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hash_cache_notices_a_changed_file() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("a.csv");
        std::fs::write(&f, "x").unwrap();
        let mut c = HashCache::open(d.path());
        let h1 = c.sha256(&f).unwrap();
        assert_eq!(h1, "2d711642b726b04401627ca9fbac32f5c8530fb1903cc4db02258717921a4881");
        c.save();
        std::fs::write(&f, "yy").unwrap();
        let mut c = HashCache::open(d.path());
        assert_ne!(c.sha256(&f).unwrap(), h1);
    }
}
