//! Reading a `vibe-train eval` folder (`eval.json`, version 1, and `eval.md`) for the report.
//!
//! Only the fields the report uses are read; unknown fields are ignored, so the report keeps
//! working when the evaluation adds some. Every field the report reads is looked up by the names
//! of the evaluation's schema (`jsd_speed`, `jsd_occupancy`, `jsd_joint`, `collision_rate`, …).

use anyhow::{anyhow, bail, Context, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The schema version this reader understands.
pub const VERSION: u64 = 1;

/// A summary over windows and seeds: mean, sample standard deviation, count.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct EvalStat {
    /// Mean (`null` when no value was defined).
    #[serde(default)]
    pub mean: Option<f64>,
    /// Sample standard deviation.
    #[serde(default)]
    pub std: Option<f64>,
    /// Values averaged.
    #[serde(default)]
    pub n: u64,
}

/// One metric of the evaluation: key, label, which direction is better.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct MetricInfo {
    /// Key in the `metrics` maps.
    pub key: String,
    /// Short label (the column of eval.md).
    #[serde(default)]
    pub label: String,
    /// `lower` or `higher`.
    #[serde(default)]
    pub better: String,
}

/// One held-out test window.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct Window {
    /// Index of the window.
    pub index: u64,
    /// First frame of the window in the test data.
    pub start_frame: u64,
    /// Steps (frames) of the window.
    pub steps: u64,
}

/// A model-selection candidate: a saved snapshot scored on the validation split.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Candidate {
    /// Epoch of the snapshot.
    pub epoch: u64,
    /// The metrics scored on the snapshot (`jsd_joint`, and any other the evaluation adds).
    #[serde(flatten)]
    pub values: BTreeMap<String, serde_json::Value>,
}

/// Model selection of a run.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Selection {
    /// The scored snapshots.
    #[serde(default)]
    pub candidates: Vec<Candidate>,
}

/// One simulated window of a run.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct PerWindow {
    /// The window's index.
    pub window: u64,
    /// Its first frame.
    #[serde(default)]
    pub start_frame: u64,
    /// Seed of the evaluation pass (`null`: deterministic mean actions).
    #[serde(default)]
    pub eval_seed: Option<u64>,
    /// The simulated window as trajectory CSV, relative to the eval folder.
    #[serde(default)]
    pub rollout_csv: Option<String>,
}

/// One evaluated run.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct EvalRun {
    /// The run folder (or `expert` / `zero`).
    #[serde(default)]
    pub run: String,
    /// Algorithm name.
    pub algorithm: String,
    /// Training seed.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Epoch of the chosen snapshot.
    #[serde(default)]
    pub selected_epoch: Option<u64>,
    /// Model selection on the validation split, if it was done.
    #[serde(default)]
    pub selection: Option<Selection>,
    /// Metrics over every window and eval seed.
    #[serde(default)]
    pub metrics: BTreeMap<String, EvalStat>,
    /// The simulated windows.
    #[serde(default)]
    pub per_window: Vec<PerWindow>,
}

/// Runs pooled by algorithm.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct EvalAlgorithm {
    /// Algorithm name.
    pub algorithm: String,
    /// Runs pooled.
    #[serde(default)]
    pub runs: u64,
    /// Their training seeds.
    #[serde(default)]
    pub seeds: Vec<u64>,
    /// Mean ± std over windows × seeds.
    #[serde(default)]
    pub metrics: BTreeMap<String, EvalStat>,
}

/// The real-data floor.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Floor {
    /// How the data was halved.
    #[serde(default)]
    pub method: String,
    /// Metrics between the two halves.
    #[serde(default)]
    pub metrics: BTreeMap<String, EvalStat>,
}

/// `eval.json`, the parts the report reads.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct EvalFile {
    /// Schema version.
    pub version: u64,
    /// The scene map the evaluation used.
    #[serde(default)]
    pub scene: Option<String>,
    /// The test data it used.
    #[serde(default)]
    pub test: Option<String>,
    /// Steps per window.
    #[serde(default)]
    pub window_steps: Option<u64>,
    /// Frame interval, seconds.
    #[serde(default)]
    pub dt_s: Option<f64>,
    /// The held-out windows.
    #[serde(default)]
    pub windows: Vec<Window>,
    /// The metrics, in eval.md's column order.
    #[serde(default)]
    pub metrics: Vec<MetricInfo>,
    /// The real-data floor.
    #[serde(default)]
    pub floor: Option<Floor>,
    /// Per run.
    #[serde(default)]
    pub runs: Vec<EvalRun>,
    /// Per algorithm.
    #[serde(default)]
    pub algorithms: Vec<EvalAlgorithm>,
}

/// An evaluation folder: `eval.json` parsed and `eval.md` (if present) as text.
#[derive(Debug, Clone)]
pub struct Eval {
    /// The folder.
    pub dir: PathBuf,
    /// `eval.json`.
    pub file: EvalFile,
    /// `eval.md`, if the folder holds one.
    pub markdown: Option<String>,
}

impl Eval {
    /// The label of a metric key (the key itself when the file does not list it).
    pub fn label(&self, key: &str) -> String {
        self.file
            .metrics
            .iter()
            .find(|m| m.key == key && !m.label.is_empty())
            .map(|m| m.label.clone())
            .unwrap_or_else(|| key.to_string())
    }

    /// A path written in eval.json, resolved against the eval folder when relative.
    pub fn resolve(&self, p: &str) -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.dir.join(p)
        }
    }
}

/// Parses `eval.json` text; errors name the file, and serde's line and column.
pub fn parse_eval(text: &str, source: &Path) -> Result<EvalFile> {
    let f: EvalFile = serde_json::from_str(text).map_err(|e| anyhow!("{}: {e}", source.display()))?;
    if f.version != VERSION {
        bail!("{}: version {} (this report reads version {VERSION})", source.display(), f.version);
    }
    Ok(f)
}

/// Reads an evaluation folder (`eval.json` required, `eval.md` optional).
pub fn read_eval(dir: &Path) -> Result<Eval> {
    let path = dir.join("eval.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("reading {} (is {} a `vibe-train eval` folder?)", path.display(), dir.display()))?;
    let file = parse_eval(&text, &path)?;
    let md = dir.join("eval.md");
    let markdown = if md.exists() {
        Some(std::fs::read_to_string(&md).with_context(|| format!("reading {}", md.display()))?)
    } else {
        None
    };
    Ok(Eval { dir: dir.to_path_buf(), file, markdown })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small eval.json in the schema's shape.
    pub(crate) const SAMPLE: &str = r#"{
      "version": 1, "scene": "s.geojson", "test": "test.csv", "validation": null,
      "window_steps": 4000, "dt_s": 0.0667, "eval_seeds": [],
      "windows": [{"index": 0, "start_frame": 10, "steps": 100}],
      "metrics": [{"key": "jsd_joint", "label": "JSD vel-occ", "better": "lower", "weight": 0}],
      "floor": {"method": "window-halves", "pairs": 1, "metrics": {"jsd_joint": {"mean": 0.1, "std": 0, "n": 1}}},
      "runs": [{"run": "r", "algorithm": "gail", "seed": 1, "policy": "p", "selected_epoch": 3,
                "selection": {"split": "validation", "metric": "jsd_joint",
                              "candidates": [{"epoch": 3, "path": "x", "jsd_joint": 0.4}, {"epoch": 6, "path": "y", "jsd_joint": null}]},
                "metrics": {"jsd_joint": {"mean": 0.3, "std": null, "n": 1}},
                "per_window": [{"window": 0, "start_frame": 10, "eval_seed": null, "controlled_cars": 3,
                                "rollout_csv": "rollouts/r_w0.csv", "metrics": {"jsd_joint": 0.3}}]}],
      "algorithms": [{"algorithm": "gail", "runs": 1, "seeds": [1], "metrics": {"jsd_joint": {"mean": 0.3, "std": 0, "n": 1}}}]
    }"#;

    #[test]
    fn the_schema_sample_parses_and_bad_files_are_named() {
        let f = parse_eval(SAMPLE, Path::new("e.json")).unwrap();
        assert_eq!(f.runs[0].selection.as_ref().unwrap().candidates[1].epoch, 6);
        assert_eq!(f.algorithms[0].metrics["jsd_joint"].mean, Some(0.3));
        assert_eq!(f.runs[0].metrics["jsd_joint"].std, None);
        let e = parse_eval("{\"version\": 2}", Path::new("e.json")).unwrap_err().to_string();
        assert!(e.contains("e.json") && e.contains("version 2"), "{e}");
        let e = parse_eval("{\"version\": 1,\n \"runs\": 3}", Path::new("e.json")).unwrap_err().to_string();
        assert!(e.starts_with("e.json:") && e.contains("line 2"), "{e}");
    }
}
