//! Reading `vibe-train train` run folders (`metrics.jsonl`, `summary.json`) and the statistics
//! over seeds that the report draws.
//!
//! `metrics.jsonl` is read field by field (a JSON object per line, numbers looked up by name)
//! rather than into the trainer's `EpochMetrics`, so that a report can still be drawn from runs
//! written by an older or newer trainer: only `epoch` is required on every line.

use anyhow::{anyhow, bail, Context, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The algorithms in the order the report shows them (others follow alphabetically).
pub const ORDER: [&str; 4] = ["bc", "gail", "ps-gail", "horizon-gail"];

/// The closed-loop check of `summary.json` (see `learn::check::ClosedLoop`).
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopSummary {
    /// Tracks driven.
    pub tracks: f64,
    /// Per check time: (check time s, tracks still driving, mean distance m, median distance m);
    /// distances are `None` where no track was left (written as `null`).
    pub at: Vec<(f64, f64, Option<f64>, Option<f64>)>,
    /// Tracks whose episode ended in a collision.
    pub collisions: f64,
    /// Tracks that reached their goal.
    pub goals: f64,
}

/// One training run folder.
#[derive(Debug, Clone)]
pub struct Run {
    /// The folder.
    pub dir: PathBuf,
    /// Algorithm name (`bc`, `gail`, `ps-gail`, `horizon-gail`, …).
    pub algorithm: String,
    /// Seed.
    pub seed: u64,
    /// One map per `metrics.jsonl` line: every numeric field by name (`epoch` included).
    pub epochs: Vec<BTreeMap<String, f64>>,
    /// The closed-loop check of `summary.json`, if the run has one.
    pub closed_loop: Option<ClosedLoopSummary>,
    /// `interactions` of `summary.json` (else of the last metrics line).
    pub interactions: u64,
}

impl Run {
    /// The epoch numbers of the run.
    pub fn epoch_numbers(&self) -> Vec<f64> {
        self.epochs.iter().filter_map(|m| m.get("epoch").copied()).collect()
    }
}

/// The check times of `summary.json`'s `closed_loop.at`, in order.
pub use crate::learn::check::TIMES_S as CHECK_TIMES_S;

/// Parses `metrics.jsonl`: one JSON object per line; blank lines are skipped. Errors name the
/// file and the line.
pub fn parse_metrics(text: &str, source: &Path) -> Result<Vec<BTreeMap<String, f64>>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let n = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value =
            serde_json::from_str(line).map_err(|e| anyhow!("{}:{n}: not a JSON object: {e}", source.display()))?;
        let obj = v.as_object().ok_or_else(|| anyhow!("{}:{n}: expected a JSON object", source.display()))?;
        let mut m = BTreeMap::new();
        for (k, v) in obj {
            if let Some(x) = v.as_f64() {
                m.insert(k.clone(), x);
            }
        }
        match obj.get("epoch").and_then(|e| e.as_u64()) {
            Some(_) => {}
            None => bail!("{}:{n}: field `epoch` missing or not a non-negative integer", source.display()),
        }
        out.push(m);
    }
    if out.is_empty() {
        bail!("{}: no epochs (the file is empty)", source.display());
    }
    Ok(out)
}

fn parse_closed_loop(v: &serde_json::Value, source: &Path) -> Result<Option<ClosedLoopSummary>> {
    let Some(cl) = v.get("closed_loop") else { return Ok(None) };
    let bad = |what: &str| anyhow!("{}: closed_loop.{what}", source.display());
    let num = |key: &str| cl.get(key).and_then(|x| x.as_f64()).ok_or_else(|| bad(&format!("{key}: expected a number")));
    let at = cl.get("at").and_then(|a| a.as_array()).ok_or_else(|| bad("at: expected an array"))?;
    let mut rows = Vec::new();
    for (k, row) in at.iter().enumerate() {
        let r = row
            .as_array()
            .filter(|r| r.len() == 3)
            .ok_or_else(|| bad(&format!("at[{k}]: expected [n, mean_m, median_m]")))?;
        let n = r[0].as_f64().ok_or_else(|| bad(&format!("at[{k}][0]: expected a number")))?;
        let t = CHECK_TIMES_S.get(k).copied().unwrap_or(f64::NAN);
        rows.push((t, n, r[1].as_f64(), r[2].as_f64()));
    }
    Ok(Some(ClosedLoopSummary {
        tracks: num("tracks")?,
        at: rows,
        collisions: num("collisions")?,
        goals: num("goals")?,
    }))
}

/// Reads one run folder: `metrics.jsonl` (required) and `summary.json` (optional).
pub fn read_run(dir: &Path) -> Result<Run> {
    if !dir.is_dir() {
        bail!("{}: not a folder (expected a `vibe-train train` output folder)", dir.display());
    }
    let mpath = dir.join("metrics.jsonl");
    let text = std::fs::read_to_string(&mpath)
        .with_context(|| format!("reading {} (is {} a training run folder?)", mpath.display(), dir.display()))?;
    let epochs = parse_metrics(&text, &mpath)?;
    // Algorithm and seed: from the first metrics line (checked against every other line).
    let first: serde_json::Value = serde_json::from_str(text.lines().find(|l| !l.trim().is_empty()).unwrap_or("{}"))
        .map_err(|e| anyhow!("{}:1: {e}", mpath.display()))?;
    let mut algorithm = first.get("algorithm").and_then(|s| s.as_str()).map(str::to_string);
    let mut seed = first.get("seed").and_then(|s| s.as_u64());
    let spath = dir.join("summary.json");
    let mut closed_loop = None;
    let mut interactions = epochs.last().and_then(|m| m.get("interactions")).copied().unwrap_or(0.0) as u64;
    if spath.exists() {
        let stext = std::fs::read_to_string(&spath).with_context(|| format!("reading {}", spath.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&stext).map_err(|e| anyhow!("{}: not JSON: {e}", spath.display()))?;
        if algorithm.is_none() {
            algorithm = v.get("algorithm").and_then(|s| s.as_str()).map(str::to_string);
        }
        if seed.is_none() {
            seed = v.get("seed").and_then(|s| s.as_u64());
        }
        if let Some(i) = v.get("interactions").and_then(|i| i.as_u64()) {
            interactions = i;
        }
        closed_loop = parse_closed_loop(&v, &spath)?;
    }
    let algorithm = algorithm
        .ok_or_else(|| anyhow!("{}:1: field `algorithm` missing (and no summary.json names it)", mpath.display()))?;
    Ok(Run { dir: dir.to_path_buf(), algorithm, seed: seed.unwrap_or(0), epochs, closed_loop, interactions })
}

/// Sorts algorithm names: [`ORDER`] first, then the others alphabetically.
pub fn sort_algorithms(names: &mut [String]) {
    let rank = |s: &str| ORDER.iter().position(|o| *o == s).unwrap_or(ORDER.len());
    names.sort_by(|a, b| rank(a).cmp(&rank(b)).then_with(|| a.cmp(b)));
}

/// The runs grouped by algorithm, in report order; within an algorithm, by seed.
pub fn group(runs: &[Run]) -> Vec<(String, Vec<&Run>)> {
    let mut names: Vec<String> = runs.iter().map(|r| r.algorithm.clone()).collect();
    names.sort();
    names.dedup();
    sort_algorithms(&mut names);
    names
        .into_iter()
        .map(|n| {
            let mut rs: Vec<&Run> = runs.iter().filter(|r| r.algorithm == n).collect();
            rs.sort_by_key(|r| r.seed);
            (n, rs)
        })
        .collect()
}

/// Mean, smallest, largest and standard deviation (population) of some values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
    /// Standard deviation (over the values, not of the mean).
    pub std: f64,
    /// How many values.
    pub n: usize,
}

/// [`Stat`] of the finite values; `None` when there is none.
pub fn stat(values: &[f64]) -> Option<Stat> {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
    let min = v.iter().copied().fold(f64::INFINITY, f64::min);
    let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some(Stat { mean, min, max, std: var.sqrt(), n: v.len() })
}

/// A trailing moving average over `window` values (NaN values are left out of each window).
pub fn smooth(values: &[f64], window: usize) -> Vec<f64> {
    let w = window.max(1);
    (0..values.len())
        .map(|i| {
            let lo = (i + 1).saturating_sub(w);
            stat(&values[lo..=i]).map(|s| s.mean).unwrap_or(f64::NAN)
        })
        .collect()
}

/// One point of a curve over seeds: epoch, and the statistics of the (smoothed) per-seed values.
pub type CurvePoint = (f64, Stat);

/// The curve of `field` over epochs for a group of runs: each run's values are smoothed with a
/// trailing window of `window` epochs, then summarised over the runs at every epoch that at
/// least one run has. `None` when the field is absent or identically zero in every run (the
/// quantity does not apply to the algorithm, e.g. `bc_mse` of GAIL).
pub fn curve(runs: &[&Run], field: &str, window: usize) -> Option<Vec<CurvePoint>> {
    let mut by_epoch: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    let mut any = false;
    for r in runs {
        let raw: Vec<(u64, f64)> = r
            .epochs
            .iter()
            .filter_map(|m| Some((*m.get("epoch")? as u64, m.get(field).copied().unwrap_or(f64::NAN))))
            .collect();
        any |= raw.iter().any(|(_, v)| v.is_finite() && *v != 0.0);
        let vals: Vec<f64> = raw.iter().map(|p| p.1).collect();
        for ((e, _), s) in raw.iter().zip(smooth(&vals, window)) {
            by_epoch.entry(*e).or_default().push(s);
        }
    }
    if !any {
        return None;
    }
    let pts: Vec<CurvePoint> = by_epoch.into_iter().filter_map(|(e, v)| Some((e as f64, stat(&v)?))).collect();
    (!pts.is_empty()).then_some(pts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_lines_are_parsed_and_bad_lines_named() {
        let p = Path::new("m.jsonl");
        let ok = "{\"epoch\":0,\"algorithm\":\"gail\",\"mean_reward\":1.5}\n\n{\"epoch\":1,\"mean_reward\":2}\n";
        let m = parse_metrics(ok, p).unwrap();
        assert_eq!(m.len(), 2);
        assert_eq!(m[1]["mean_reward"], 2.0);
        let e = parse_metrics("{\"epoch\":0}\n{\"epoch\":1,\n", p).unwrap_err().to_string();
        assert!(e.starts_with("m.jsonl:2:"), "{e}");
        let e = parse_metrics("{\"epoch\":0}\n[1,2]\n", p).unwrap_err().to_string();
        assert!(e.starts_with("m.jsonl:2:"), "{e}");
        let e = parse_metrics("{\"epoch\":-1}\n", p).unwrap_err().to_string();
        assert!(e.contains("m.jsonl:1:") && e.contains("epoch"), "{e}");
        assert!(parse_metrics("", p).unwrap_err().to_string().contains("empty"));
    }

    #[test]
    fn stats_smoothing_and_curves() {
        let s = stat(&[1.0, 3.0, f64::NAN]).unwrap();
        assert_eq!((s.mean, s.min, s.max, s.std, s.n), (2.0, 1.0, 3.0, 1.0, 2));
        assert!(stat(&[f64::NAN]).is_none());
        assert_eq!(smooth(&[1.0, 3.0, 5.0], 2), vec![1.0, 2.0, 4.0]);
        let run = |seed: u64, k: f64| Run {
            dir: PathBuf::new(),
            algorithm: "gail".into(),
            seed,
            epochs: (0..3)
                .map(|e| {
                    BTreeMap::from([("epoch".to_string(), e as f64), ("r".into(), k * e as f64), ("z".into(), 0.0)])
                })
                .collect(),
            closed_loop: None,
            interactions: 0,
        };
        let (a, b) = (run(1, 1.0), run(2, 3.0));
        let c = curve(&[&a, &b], "r", 1).unwrap();
        assert_eq!(c.len(), 3);
        assert_eq!((c[2].1.mean, c[2].1.min, c[2].1.max), (4.0, 2.0, 6.0));
        assert!(curve(&[&a, &b], "z", 1).is_none(), "identically zero: not applicable");
        assert!(curve(&[&a, &b], "missing", 1).is_none());
        let mut names = vec!["zz".to_string(), "horizon-gail".into(), "bc".into(), "aa".into()];
        sort_algorithms(&mut names);
        assert_eq!(names, ["bc", "horizon-gail", "aa", "zz"]);
    }
}
