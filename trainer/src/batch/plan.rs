//! The plan file (`nightly.toml`): scenes, algorithms, seeds, budget, evaluation and where the
//! outputs go. Parsed with the workspace's one TOML loader, so a misspelt key, a wrong type or a
//! missing file is one line naming the file, the line and the key.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use vibe_shared::error::{FormatError, Result};
use vibe_shared::formats::config::{parse_toml_validated, Validate};

use crate::learn::config::Algorithm;

/// The commented example printed by `vibe-train batch --example-plan` (and parsed by a test, so
/// it cannot go stale).
pub const EXAMPLE_PLAN: &str = r#"# vibe-train batch plan: every night, each scene's new hourly trajectory files become fresh
# policies. Relative paths are relative to this file. Run it with
#   vibe-train batch run --plan nightly.toml                     # on this machine
#   vibe-train batch run --plan nightly.toml --executor slurm    # one sbatch job per step

# Where everything goes: store/ (one folder per step, named by the hash of its inputs, so an
# unchanged step is never redone), logs/, scenes/<name>/ (the exported policy and the files it
# was trained on), index.html (the summary, linking every scene's report and policy).
out = "nightly"

# One [[scene]] per roadside box.
[[scene]]
name = "roundabout-north"            # letters, digits, '-' and '_'
map = "maps/north.geojson"           # a scene GeoJSON, or a Lanelet2 map (.osm) imported first
camera = "maps/north.camera.toml"    # optional: the box's camera file (listed, hashed, in the summary)
trajectories = "boxes/north"         # a folder (its *.csv) or a glob ("boxes/north/trajectories-*.csv");
                                     # files still being written (*.partial) are never read
# keep_last = 48                     # train on the newest 48 files only (by name; default: all)
# lanelet2_origin = "0,0"            # Lanelet2 maps: projection origin LAT,LON (INTERACTION: 0,0)
# lanelet2_utm_offset = "32,0,0"     # or ZONE,EASTING,NORTHING (inD / rounD)

[prepare]
split = "0.7,0.15,0.15"              # train, validation, test fractions of each file's time
smooth = "none"                      # none, ma:N or sg:N
# resample = 10.0                    # Hz
extra_args = []                      # more `vibe-train prepare` options, verbatim

[train]
algorithms = ["bc", "gail", "ps-gail", "horizon-gail"]
seeds = [1, 2, 3]
epochs = 300                         # per GAIL / PS-GAIL / Horizon GAIL run
bc_epochs = 1300                     # per BC run
init_from_bc = true                  # the adversarial runs start from the BC run of their seed
# config = "train.toml"              # a `vibe-train train --example-config` file

[eval]
window = 300                         # steps per evaluation window
select = "targets"                   # snapshot choice on the validation windows: targets or jsd
max_snapshots = 0                    # 0: every snapshot
baselines = ["builtin:cv", "builtin:linear"]

[local]
jobs = 0                             # steps at once; 0: one per core (each training run uses one torch thread)

[slurm]
# partition = "cpu"
# account = "traffic"
cpus_per_task = 1
mem = "4G"
time_train = "12:00:00"              # per training job (a preempted job resumes from its checkpoint)
time_other = "01:00:00"              # prepare, evaluation, report, export
extra_args = []                      # more sbatch options, verbatim (e.g. ["--qos=night"])
"#;

/// One scene: a map, its camera, its boxes' trajectory files.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenePlan {
    /// Folder-safe name.
    pub name: String,
    /// Scene GeoJSON or Lanelet2 OSM map.
    pub map: PathBuf,
    /// The box's camera file.
    #[serde(default)]
    pub camera: Option<PathBuf>,
    /// A folder or a glob of trajectory CSVs.
    pub trajectories: String,
    /// Use only the newest N files.
    #[serde(default)]
    pub keep_last: Option<usize>,
    /// Lanelet2: `--origin`.
    #[serde(default)]
    pub lanelet2_origin: Option<String>,
    /// Lanelet2: `--utm-offset`.
    #[serde(default)]
    pub lanelet2_utm_offset: Option<String>,
}

impl ScenePlan {
    /// Whether the map is a Lanelet2 OSM file (imported to GeoJSON first).
    pub fn is_lanelet2(&self) -> bool {
        self.map.extension().is_some_and(|e| e.eq_ignore_ascii_case("osm"))
    }
}

/// `[prepare]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PreparePlan {
    pub split: String,
    pub smooth: String,
    pub resample: Option<f64>,
    pub extra_args: Vec<String>,
}

impl Default for PreparePlan {
    fn default() -> Self {
        Self { split: "0.7,0.15,0.15".into(), smooth: "none".into(), resample: None, extra_args: vec![] }
    }
}

/// `[train]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainPlan {
    pub algorithms: Vec<Algorithm>,
    pub seeds: Vec<u64>,
    pub epochs: usize,
    pub bc_epochs: Option<usize>,
    pub init_from_bc: bool,
    pub config: Option<PathBuf>,
}

impl Default for TrainPlan {
    fn default() -> Self {
        Self {
            algorithms: Algorithm::ALL.to_vec(),
            seeds: vec![1, 2, 3],
            epochs: 300,
            bc_epochs: None,
            init_from_bc: true,
            config: None,
        }
    }
}

impl TrainPlan {
    /// Epochs of a run of `algo`.
    pub fn epochs_of(&self, algo: Algorithm) -> usize {
        match algo {
            Algorithm::Bc => self.bc_epochs.unwrap_or(self.epochs),
            _ => self.epochs,
        }
    }
}

/// `[eval]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalPlan {
    pub window: Option<usize>,
    pub select: String,
    pub max_snapshots: usize,
    pub baselines: Vec<String>,
}

impl Default for EvalPlan {
    fn default() -> Self {
        Self {
            window: None,
            select: "targets".into(),
            max_snapshots: 0,
            baselines: vec!["builtin:cv".into(), "builtin:linear".into()],
        }
    }
}

/// `[local]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalPlan {
    /// Steps at once; 0: one per core.
    pub jobs: usize,
}

/// `[slurm]`: the resources each job asks for.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlurmPlan {
    pub partition: Option<String>,
    pub account: Option<String>,
    pub cpus_per_task: u32,
    pub mem: String,
    pub time_train: String,
    pub time_other: String,
    pub extra_args: Vec<String>,
}

impl Default for SlurmPlan {
    fn default() -> Self {
        Self {
            partition: None,
            account: None,
            cpus_per_task: 1,
            mem: "4G".into(),
            time_train: "12:00:00".into(),
            time_other: "01:00:00".into(),
            extra_args: vec![],
        }
    }
}

/// The plan file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanFile {
    pub out: PathBuf,
    #[serde(rename = "scene")]
    pub scenes: Vec<ScenePlan>,
    #[serde(default)]
    pub prepare: PreparePlan,
    #[serde(default)]
    pub train: TrainPlan,
    #[serde(default)]
    pub eval: EvalPlan,
    #[serde(default)]
    pub local: LocalPlan,
    #[serde(default)]
    pub slurm: SlurmPlan,
}

/// A parsed, checked plan with its paths made absolute.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The plan file.
    pub source: PathBuf,
    /// What it says, every relative path resolved against the plan's folder.
    pub file: PlanFile,
}

fn is_name(s: &str) -> bool {
    !s.is_empty() && s.len() <= 64 && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

fn resolve(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

fn time_ok(t: &str) -> bool {
    // Slurm's forms: MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM, D-HH:MM:SS
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, t),
    };
    let num = |s: &str| !s.is_empty() && s.len() <= 4 && s.chars().all(|c| c.is_ascii_digit());
    days.is_none_or(num) && !rest.is_empty() && rest.split(':').count() <= 3 && rest.split(':').all(num)
}

impl Validate for PlanFile {
    fn validate(&self, source: &Path) -> Result<()> {
        let base = source.parent().unwrap_or(Path::new("."));
        let key = |k: String, m: String| Err(FormatError::key(source, k, m));
        // a file the plan names (relative to the plan) must exist
        let file = |k: &str, p: Option<&Path>| match p.map(|p| resolve(base, p)) {
            Some(f) if !f.is_file() => key(k.into(), format!("no such file: {}", f.display())),
            _ => Ok(()),
        };
        if self.scenes.is_empty() {
            return key("scene".into(), "the plan has no [[scene]]".into());
        }
        for (i, s) in self.scenes.iter().enumerate() {
            if !is_name(&s.name) {
                return key(
                    format!("scene[{i}].name"),
                    format!("{:?}: use letters, digits, '-' and '_' (at most 64)", s.name),
                );
            }
            if let Some(j) = self.scenes[..i].iter().position(|o| o.name == s.name) {
                return key(format!("scene[{i}].name"), format!("{:?} is also scene {}'s name", s.name, j + 1));
            }
            file(&format!("scene[{i}].map"), Some(&s.map))?;
            file(&format!("scene[{i}].camera"), s.camera.as_deref())?;
            if s.trajectories.trim().is_empty() {
                return key(format!("scene[{i}].trajectories"), "empty: give a folder or a glob".into());
            }
            if let Err(e) = glob::Pattern::new(&s.trajectories) {
                return key(format!("scene[{i}].trajectories"), format!("not a glob: {e}"));
            }
            if s.keep_last == Some(0) {
                return key(format!("scene[{i}].keep_last"), "must be at least 1".into());
            }
            if !s.is_lanelet2() && (s.lanelet2_origin.is_some() || s.lanelet2_utm_offset.is_some()) {
                return key(
                    format!("scene[{i}].map"),
                    "lanelet2_origin / lanelet2_utm_offset need a Lanelet2 map (.osm)".into(),
                );
            }
        }
        let t = &self.train;
        if t.algorithms.is_empty() {
            return key("train.algorithms".into(), "no algorithm".into());
        }
        if let Some(a) = t.algorithms.iter().enumerate().find(|(i, a)| t.algorithms[..*i].contains(a)) {
            return key("train.algorithms".into(), format!("{} is named twice", a.1.name()));
        }
        if t.seeds.is_empty() {
            return key("train.seeds".into(), "no seed".into());
        }
        if let Some((_, s)) = t.seeds.iter().enumerate().find(|(i, s)| t.seeds[..*i].contains(s)) {
            return key("train.seeds".into(), format!("seed {s} is named twice"));
        }
        if t.epochs == 0 || t.bc_epochs == Some(0) {
            return key(
                if t.epochs == 0 { "train.epochs" } else { "train.bc_epochs" }.into(),
                "must be at least 1".into(),
            );
        }
        file("train.config", t.config.as_deref())?;
        if !matches!(self.eval.select.as_str(), "targets" | "jsd") {
            return key("eval.select".into(), format!("{:?}: targets or jsd", self.eval.select));
        }
        if self.eval.window == Some(0) {
            return key("eval.window".into(), "must be at least 1".into());
        }
        if let Some(r) = self.prepare.resample {
            if !(r.is_finite() && r > 0.0) {
                return key("prepare.resample".into(), format!("must be a rate > 0 Hz, got {r}"));
            }
        }
        let sl = &self.slurm;
        if sl.cpus_per_task == 0 {
            return key("slurm.cpus_per_task".into(), "must be at least 1".into());
        }
        for (k, v) in [("slurm.time_train", &sl.time_train), ("slurm.time_other", &sl.time_other)] {
            if !time_ok(v) {
                return key(k.into(), format!("{v:?} is not a Slurm time (HH:MM:SS or D-HH:MM:SS)"));
            }
        }
        Ok(())
    }
}

impl Plan {
    /// Read and check a plan file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| FormatError::file(path, format!("cannot read: {e}")))?;
        Self::parse(&text, path)
    }

    /// Parse plan text that came from `path` (relative paths are against its folder).
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
        let mut file: PlanFile = parse_toml_validated(text, &abs)?;
        let base = abs.parent().unwrap_or(Path::new(".")).to_path_buf();
        file.out = resolve(&base, &file.out);
        for s in &mut file.scenes {
            s.map = resolve(&base, &s.map);
            s.camera = s.camera.as_ref().map(|c| resolve(&base, c));
            if !Path::new(&s.trajectories).is_absolute() {
                s.trajectories = base.join(&s.trajectories).to_string_lossy().into_owned();
            }
        }
        file.train.config = file.train.config.as_ref().map(|c| resolve(&base, c));
        Ok(Self { source: abs, file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_files(text: &str) -> (tempfile::TempDir, PathBuf) {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join("maps")).unwrap();
        std::fs::create_dir_all(d.path().join("boxes/north")).unwrap();
        std::fs::write(d.path().join("maps/north.geojson"), "{}").unwrap();
        std::fs::write(d.path().join("maps/north.camera.toml"), "").unwrap();
        let p = d.path().join("nightly.toml");
        std::fs::write(&p, text).unwrap();
        (d, p)
    }

    #[test]
    fn the_example_parses_with_its_files_present() {
        let (d, p) = with_files(EXAMPLE_PLAN);
        let plan = Plan::read(&p).unwrap();
        assert_eq!(plan.file.scenes.len(), 1);
        assert_eq!(plan.file.train.algorithms, Algorithm::ALL.to_vec());
        assert_eq!(plan.file.train.epochs_of(Algorithm::Bc), 1300);
        assert_eq!(plan.file.out, std::path::absolute(d.path()).unwrap().join("nightly"));
    }

    #[test]
    fn unknown_keys_and_missing_files_name_file_line_and_key() {
        let text = EXAMPLE_PLAN.replace("epochs = 300 ", "epoch = 300 ");
        let (_d, p) = with_files(&text);
        let e = Plan::read(&p).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("train.epoch"), "{e}");
        let line = EXAMPLE_PLAN.lines().position(|l| l.starts_with("epochs = 300")).unwrap() + 1;
        assert_eq!(e.location.line, Some(line), "{e}");

        let text = EXAMPLE_PLAN.replace("maps/north.geojson", "maps/south.geojson");
        let (_d, p) = with_files(&text);
        let e = Plan::read(&p).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("scene[0].map"), "{e}");
        let line = EXAMPLE_PLAN.lines().position(|l| l.starts_with("map = ")).unwrap() + 1;
        assert_eq!(e.location.line, Some(line), "{e}");
        assert!(e.to_string().contains("south.geojson") && e.to_string().contains("nightly.toml"), "{e}");

        let text = EXAMPLE_PLAN.replace("\"ps-gail\"", "\"ps_gail\"");
        let (_d, p) = with_files(&text);
        let e = Plan::read(&p).unwrap_err();
        assert!(e.to_string().contains("ps_gail") && e.location.line.is_some(), "{e}");
    }

    #[test]
    fn bad_values_are_refused() {
        for (from, to, field) in [
            ("seeds = [1, 2, 3]", "seeds = [1, 1]", "train.seeds"),
            ("name = \"roundabout-north\"", "name = \"north/../x\"", "scene[0].name"),
            ("time_train = \"12:00:00\"", "time_train = \"noon\"", "slurm.time_train"),
            ("select = \"targets\"", "select = \"best\"", "eval.select"),
            ("# resample = 10.0", "resample = nan", "prepare.resample"),
        ] {
            let text = EXAMPLE_PLAN.replace(from, to);
            assert_ne!(text, EXAMPLE_PLAN, "{from}");
            let (_d, p) = with_files(&text);
            let e = Plan::read(&p).unwrap_err();
            assert_eq!(e.location.field.as_deref(), Some(field), "{e}");
            assert!(e.location.line.is_some(), "{e}");
        }
    }

    #[test]
    fn slurm_times() {
        for t in ["30", "10:00", "12:00:00", "1-00", "2-12:00:00"] {
            assert!(time_ok(t), "{t}");
        }
        for t in ["", "noon", "1:2:3:4", "-1", "1-"] {
            assert!(!time_ok(t), "{t}");
        }
    }

    proptest::proptest! {
        /// Any text, and the example with any one byte range replaced, is a plan or an error
        /// with the plan's path; never a panic.
        #[test]
        fn any_text_is_a_plan_or_an_error(text in "\\PC{0,400}", at in 0usize..3000, len in 0usize..40, with in "\\PC{0,20}") {
            let p = Path::new("/nonexistent/nightly.toml");
            if let Err(e) = Plan::parse(&text, p) {
                proptest::prop_assert!(e.to_string().contains("nightly.toml"));
            }
            let mut ex = EXAMPLE_PLAN.to_owned();
            let a = ex.char_indices().map(|(i, _)| i).nth(at % ex.chars().count()).unwrap_or(0);
            let b = ex[a..].char_indices().map(|(i, _)| a + i).nth(len).unwrap_or(ex.len());
            ex.replace_range(a..b, &with);
            if let Err(e) = Plan::parse(&ex, p) {
                proptest::prop_assert!(e.to_string().contains("nightly.toml"));
            }
        }
    }
}
