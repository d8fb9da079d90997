//! The plan as a dependency graph of steps, each a `vibe-train` command with content-addressed
//! output.
//!
//! Per scene: (import, for a Lanelet2 map) → prepare → train × algorithm × seed → evaluation on
//! the validation windows (picks the winner) and on the test windows → report → export →
//! publish. A step's key is the SHA-256 of the binary, the step's kind and of every argument,
//! where a file argument counts by its content and an upstream output by the upstream step's key
//! (so keys are known before anything runs, which is what Slurm's up-front submission needs).
//! Its output folder is `store/<kind>-<key>`: a step whose inputs, options and binary did not
//! change finds its folder done and is skipped.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::plan::{Plan, ScenePlan};
use super::store::{HashCache, Ingested};
use crate::learn::config::Algorithm;

/// What a step does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    Import,
    Prepare,
    Train,
    EvalValidation,
    EvalTest,
    Report,
    Export,
    /// Copies the exported policy to `scenes/<name>/` and records the files trained on
    /// (in-process, no command).
    Publish,
}

impl Kind {
    /// The name in step ids and folder names.
    pub fn name(self) -> &'static str {
        match self {
            Self::Import => "import",
            Self::Prepare => "prepare",
            Self::Train => "train",
            Self::EvalValidation => "eval-validation",
            Self::EvalTest => "eval-test",
            Self::Report => "report",
            Self::Export => "export",
            Self::Publish => "publish",
        }
    }
}

/// One argument of a step's command, as it counts for the key.
#[derive(Debug, Clone)]
enum Arg {
    /// Literal text.
    Lit(String),
    /// An input file: counts by its content.
    File(PathBuf),
    /// A path inside an upstream step's output: counts by that step's key.
    Up(usize, &'static str),
    /// A path inside this step's own output folder.
    Own(&'static str),
}

/// One step of the graph, resolved: what `batch step` runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Step {
    /// `<scene>/<kind>[-<algo>-s<seed>]`.
    pub id: String,
    pub scene: String,
    pub kind: Kind,
    pub algo: Option<Algorithm>,
    pub seed: Option<u64>,
    /// Ids of the steps this one needs.
    pub deps: Vec<String>,
    /// Hex SHA-256 of everything the output depends on.
    pub key: String,
    /// Output folder (absolute).
    pub dir: PathBuf,
    /// `vibe-train` arguments (empty for publish).
    pub argv: Vec<String>,
    /// Training: resumable from `dir/checkpoint`.
    pub resumable: bool,
}

/// A scene left out of this run, and why.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Skipped {
    pub scene: String,
    pub reason: String,
}

/// The whole run: every step of every scene with new data, in dependency order.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Graph {
    /// The plan file.
    pub plan: PathBuf,
    /// The output folder.
    pub out: PathBuf,
    /// The binary that runs the steps, and its SHA-256.
    pub binary: PathBuf,
    pub binary_sha256: String,
    /// The binary's length and modification time when the graph was made: a step refuses to
    /// run under a binary that changed since (its outputs would pass for the old binary's).
    #[serde(default)]
    pub binary_stamp: (u64, u128),
    pub steps: Vec<Step>,
    pub skipped: Vec<Skipped>,
    /// Per scene: the trajectory files this run trains on (path → SHA-256).
    pub inputs: BTreeMap<String, Vec<(PathBuf, String)>>,
}

impl Graph {
    /// The step with this id.
    pub fn step(&self, id: &str) -> Option<&Step> {
        self.steps.iter().find(|s| s.id == id)
    }

    /// Where `batch run` keeps the graph of the latest run.
    pub fn path_in(out: &Path) -> PathBuf {
        out.join("batch").join("graph.json")
    }

    /// Read a graph written by `batch run`.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{}: not a batch graph", path.display()))
    }

    /// Write it atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        vibe_shared::output::write_atomic(path, serde_json::to_string_pretty(self)?.as_bytes())?;
        Ok(())
    }
}

/// The trajectory files of a scene: a folder's `*.csv` or a glob's matches, never `*.partial`,
/// sorted by name, the newest `keep_last`.
pub fn scene_files(s: &ScenePlan) -> Result<Vec<PathBuf>> {
    let p = Path::new(&s.trajectories);
    let mut files: Vec<PathBuf> = if p.is_dir() {
        std::fs::read_dir(p)
            .with_context(|| format!("scene {}: reading {}", s.name, p.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|f| f.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")))
            .collect()
    } else {
        glob::glob(&s.trajectories)
            .with_context(|| format!("scene {}: bad glob {}", s.name, s.trajectories))?
            .filter_map(|r| r.ok())
            .collect()
    };
    files.retain(|f| f.is_file() && !f.to_string_lossy().ends_with(".partial"));
    files.sort();
    if let Some(n) = s.keep_last {
        let drop = files.len().saturating_sub(n);
        files.drain(..drop);
    }
    Ok(files)
}

struct Builder<'a> {
    cache: &'a mut HashCache,
    version: String,
    out: PathBuf,
    steps: Vec<(Step, Vec<Arg>)>,
}

impl Builder<'_> {
    fn add(
        &mut self,
        scene: &str,
        kind: Kind,
        run: Option<(Algorithm, u64)>,
        deps: Vec<usize>,
        args: Vec<Arg>,
    ) -> Result<usize> {
        let mut h = Sha256::new();
        h.update(b"vibe-batch-step-v1\n");
        h.update(self.version.as_bytes());
        h.update(format!("\n{}\n", kind.name()).as_bytes());
        for a in &args {
            let line = match a {
                Arg::Lit(s) => format!("lit:{s}"),
                Arg::File(p) => format!("file:{}", self.cache.sha256(p)?),
                Arg::Up(i, sub) => format!("up:{}/{sub}", self.steps[*i].0.key),
                Arg::Own(sub) => format!("own:{sub}"),
            };
            h.update(line.len().to_le_bytes());
            h.update(line.as_bytes());
        }
        // the order of the upstream steps counts too (publish has no arguments)
        for d in &deps {
            h.update(self.steps[*d].0.key.as_bytes());
        }
        let key = vibe_shared::files::hex(&h.finalize());
        let label = match run {
            Some((a, s)) => format!("{}-{}-s{s}", kind.name(), a.name()),
            None => kind.name().to_owned(),
        };
        let dir = if kind == Kind::Publish {
            self.out.join("scenes").join(scene)
        } else {
            self.out.join("store").join(format!("{label}-{}", &key[..16]))
        };
        let argv = args
            .iter()
            .map(|a| match a {
                Arg::Lit(s) => s.clone(),
                Arg::File(p) => p.to_string_lossy().into_owned(),
                Arg::Up(i, sub) => join(&self.steps[*i].0.dir, sub),
                Arg::Own(sub) => join(&dir, sub),
            })
            .collect();
        let step = Step {
            id: format!("{scene}/{label}"),
            scene: scene.to_owned(),
            kind,
            algo: run.map(|r| r.0),
            seed: run.map(|r| r.1),
            deps: deps.iter().map(|d| self.steps[*d].0.id.clone()).collect(),
            key,
            dir,
            argv,
            resumable: kind == Kind::Train,
        };
        self.steps.push((step, args));
        Ok(self.steps.len() - 1)
    }
}

fn join(dir: &Path, sub: &str) -> String {
    if sub.is_empty() {
        dir.to_string_lossy().into_owned()
    } else {
        dir.join(sub).to_string_lossy().into_owned()
    }
}

fn lits(v: &[&str]) -> Vec<Arg> {
    v.iter().map(|s| Arg::Lit((*s).to_owned())).collect()
}

/// Build the graph of `plan`: every scene with trajectory files not yet trained on (all scenes
/// with files, with `force`). `binary` runs the steps.
pub fn build(plan: &Plan, out: &Path, binary: &Path, force: bool, cache: &mut HashCache) -> Result<Graph> {
    let binary_sha256 = cache.sha256(binary)?;
    let version = format!("vibe-train {} {binary_sha256}", env!("CARGO_PKG_VERSION"));
    let mut b = Builder { cache, version, out: out.to_path_buf(), steps: vec![] };
    let mut skipped = vec![];
    let mut inputs = BTreeMap::new();
    let p = &plan.file;
    for s in &p.scenes {
        let files = scene_files(s)?;
        if files.is_empty() {
            skipped.push(Skipped {
                scene: s.name.clone(),
                reason: format!("no trajectory file matches {}", s.trajectories),
            });
            continue;
        }
        let mut hashed = Vec::with_capacity(files.len());
        for f in &files {
            hashed.push((f.clone(), b.cache.sha256(f)?));
        }
        let done = Ingested::read(&out.join("scenes").join(&s.name))?;
        let new = hashed.iter().filter(|(f, h)| !done.contains(f, h)).count();
        if new == 0 && !force {
            skipped.push(Skipped {
                scene: s.name.clone(),
                reason: format!("nothing new: its {} files were all trained on (--force to train again)", files.len()),
            });
            continue;
        }
        inputs.insert(s.name.clone(), hashed);
        add_scene(&mut b, plan, s, &files)?;
    }
    Ok(Graph {
        plan: plan.source.clone(),
        out: out.to_path_buf(),
        binary: binary.to_path_buf(),
        binary_sha256,
        binary_stamp: vibe_shared::files::stamp(binary).with_context(|| format!("reading {}", binary.display()))?,
        steps: b.steps.into_iter().map(|(s, _)| s).collect(),
        skipped,
        inputs,
    })
}

fn add_scene(b: &mut Builder<'_>, plan: &Plan, s: &ScenePlan, files: &[PathBuf]) -> Result<()> {
    let p = &plan.file;
    let n = s.name.as_str();
    // the scene GeoJSON: the map itself, or the import of a Lanelet2 map
    let (scene_arg, import): (Arg, Option<usize>) = if s.is_lanelet2() {
        let mut args = lits(&["scene", "import-lanelet2", "--map"]);
        args.push(Arg::File(s.map.clone()));
        args.extend([Arg::Lit("--out".into()), Arg::Own("scene.geojson")]);
        if let Some(o) = &s.lanelet2_origin {
            args.extend(lits(&["--origin", o]));
        }
        if let Some(u) = &s.lanelet2_utm_offset {
            args.extend(lits(&["--utm-offset", u]));
        }
        let i = b.add(n, Kind::Import, None, vec![], args)?;
        (Arg::Up(i, "scene.geojson"), Some(i))
    } else {
        (Arg::File(s.map.clone()), None)
    };
    let scene_deps: Vec<usize> = import.into_iter().collect();

    let mut args = lits(&["prepare", "--tracks"]);
    args.extend(files.iter().map(|f| Arg::File(f.clone())));
    args.extend([Arg::Lit("--scene".into()), scene_arg.clone(), Arg::Lit("--out".into()), Arg::Own("")]);
    args.extend(lits(&["--split", &p.prepare.split, "--smooth", &p.prepare.smooth]));
    if let Some(r) = p.prepare.resample {
        args.extend(lits(&["--resample", &r.to_string()]));
    }
    args.extend(p.prepare.extra_args.iter().map(|a| Arg::Lit(a.clone())));
    let prep = b.add(n, Kind::Prepare, None, scene_deps.clone(), args)?;

    let mut runs = vec![];
    let bc_first = p.train.init_from_bc && p.train.algorithms.contains(&Algorithm::Bc);
    let mut order = p.train.algorithms.clone();
    order.sort_by_key(|a| *a != Algorithm::Bc);
    let mut bc_of_seed = BTreeMap::new();
    for algo in order {
        for &seed in &p.train.seeds {
            let mut args = lits(&["train", "--algo", algo.name(), "--scene"]);
            args.push(scene_arg.clone());
            args.extend([Arg::Lit("--train".into()), Arg::Up(prep, "train.csv")]);
            args.extend([Arg::Lit("--val".into()), Arg::Up(prep, "validation.csv")]);
            args.extend([Arg::Lit("--out".into()), Arg::Own("")]);
            args.extend(lits(&["--epochs", &p.train.epochs_of(algo).to_string(), "--seed", &seed.to_string()]));
            if let Some(c) = &p.train.config {
                args.extend([Arg::Lit("--config".into()), Arg::File(c.clone())]);
            }
            let mut deps = scene_deps.clone();
            deps.push(prep);
            if algo != Algorithm::Bc && bc_first {
                let bc = bc_of_seed[&seed];
                args.extend([Arg::Lit("--init-from".into()), Arg::Up(bc, "")]);
                deps.push(bc);
            }
            let i = b.add(n, Kind::Train, Some((algo, seed)), deps, args)?;
            if algo == Algorithm::Bc {
                bc_of_seed.insert(seed, i);
            }
            runs.push(i);
        }
    }

    let eval = |b: &mut Builder<'_>, kind: Kind, split: &'static str, baselines: bool| -> Result<usize> {
        let mut args = lits(&["eval", "--scene"]);
        args.push(scene_arg.clone());
        args.extend([Arg::Lit("--test".into()), Arg::Up(prep, split)]);
        args.extend([Arg::Lit("--val".into()), Arg::Up(prep, "validation.csv")]);
        for &r in &runs {
            args.extend([Arg::Lit("--run".into()), Arg::Up(r, "")]);
        }
        if baselines {
            for base in &p.eval.baselines {
                args.extend(lits(&["--run", base]));
            }
        }
        args.extend(lits(&["--select", &p.eval.select, "--max-snapshots", &p.eval.max_snapshots.to_string()]));
        if let Some(w) = p.eval.window {
            args.extend(lits(&["--window", &w.to_string()]));
        }
        args.extend([Arg::Lit("--out".into()), Arg::Own("")]);
        let mut deps = scene_deps.clone();
        deps.push(prep);
        deps.extend(&runs);
        b.add(n, kind, None, deps, args)
    };
    let val = eval(b, Kind::EvalValidation, "validation.csv", false)?;
    let test = eval(b, Kind::EvalTest, "test.csv", true)?;

    let mut args = lits(&["report", "--runs"]);
    args.extend(runs.iter().map(|&r| Arg::Up(r, "")));
    args.extend([Arg::Lit("--eval".into()), Arg::Up(test, ""), Arg::Lit("--scene".into()), scene_arg.clone()]);
    args.extend([Arg::Lit("--data".into()), Arg::Up(prep, "test.csv"), Arg::Lit("--out".into()), Arg::Own("")]);
    let mut deps = scene_deps.clone();
    deps.extend([prep, test]);
    deps.extend(&runs);
    let report = b.add(n, Kind::Report, None, deps, args)?;

    let mut args = lits(&["export", "--from-eval"]);
    args.extend([Arg::Up(val, "eval.json"), Arg::Lit("--out".into()), Arg::Own("policy.onnx")]);
    let mut deps = vec![val];
    deps.extend(&runs);
    let export = b.add(n, Kind::Export, None, deps, args)?;

    let mut args = vec![];
    if let Some(c) = &s.camera {
        args.push(Arg::File(c.clone()));
    }
    args.extend(files.iter().map(|f| Arg::File(f.clone())));
    let publish_deps = vec![export, report, test, val];
    // publish's arguments are not a command: they make its key count the camera and the files
    let i = b.add(n, Kind::Publish, None, publish_deps, args)?;
    b.steps[i].0.argv.clear();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup(d: &Path, extra: &str) -> Plan {
        for (scene, body) in [("a", "x"), ("b", "y")] {
            std::fs::create_dir_all(d.join("boxes").join(scene)).unwrap();
            std::fs::write(d.join(format!("{scene}.geojson")), body).unwrap();
            std::fs::write(d.join("boxes").join(scene).join("h1.csv"), format!("{scene}1")).unwrap();
        }
        std::fs::write(d.join("boxes/a/h2.csv.partial"), "half").unwrap();
        std::fs::write(d.join("bin"), "a binary").unwrap();
        let text = format!(
            "out = \"out\"\n[[scene]]\nname = \"a\"\nmap = \"a.geojson\"\ntrajectories = \"boxes/a\"\n{extra}\
             [[scene]]\nname = \"b\"\nmap = \"b.geojson\"\ntrajectories = \"boxes/b/*.csv\"\n\
             [train]\nalgorithms = [\"bc\", \"gail\"]\nseeds = [1, 2]\n"
        );
        Plan::parse(&text, &d.join("nightly.toml")).unwrap()
    }

    fn keys(g: &Graph) -> BTreeMap<String, String> {
        g.steps.iter().map(|s| (s.id.clone(), s.key.clone())).collect()
    }

    #[test]
    fn keys_follow_the_inputs_and_nothing_else() {
        let t = tempfile::tempdir().unwrap();
        let d = t.path();
        let plan = setup(d, "");
        let graph_of = |plan: &Plan, force| {
            let mut c = HashCache::default();
            build(plan, &d.join("out"), &d.join("bin"), force, &mut c).unwrap()
        };
        let g = graph_of(&plan, false);
        assert_eq!(g.steps.len(), 20);
        assert!(g.skipped.is_empty());
        // dependency order, deps inside the graph, one folder per key
        for (i, s) in g.steps.iter().enumerate() {
            for dep in &s.deps {
                assert!(g.steps[..i].iter().any(|p| &p.id == dep), "{} needs {dep} first", s.id);
            }
        }
        let gail = g.step("a/train-gail-s2").unwrap();
        assert!(gail.deps.contains(&"a/train-bc-s2".to_owned()) && gail.argv.iter().any(|a| a == "--init-from"));
        assert!(g.step("a/prepare").unwrap().argv.iter().all(|a| !a.ends_with(".partial")), "a .partial file was read");
        let k0 = keys(&g);
        // the same inputs in another output folder: the same keys
        let mut c = HashCache::default();
        assert_eq!(keys(&build(&plan, &d.join("elsewhere"), &d.join("bin"), false, &mut c).unwrap()), k0);

        // a changed .partial changes nothing; a new hour of scene a changes scene a's keys only
        std::fs::write(d.join("boxes/a/h2.csv.partial"), "half and more").unwrap();
        assert_eq!(keys(&graph_of(&plan, false)), k0);
        std::fs::write(d.join("boxes/a/h2.csv"), "a2").unwrap();
        let k1 = keys(&graph_of(&plan, false));
        for (id, k) in &k1 {
            assert_eq!(k == &k0[id], id.starts_with("b/"), "{id}");
        }
        // an option changes the steps it reaches: BC's epochs reach every run, evaluation and export
        let mut p2 = plan.clone();
        p2.file.train.bc_epochs = Some(77);
        let k2 = keys(&graph_of(&p2, false));
        assert_eq!(k2["a/prepare"], k1["a/prepare"]);
        assert_ne!(k2["a/train-gail-s1"], k1["a/train-gail-s1"], "GAIL starts from BC");
        assert_ne!(k2["b/export"], k1["b/export"]);
        // the binary counts
        std::fs::write(d.join("bin"), "another binary").unwrap();
        let k3 = keys(&graph_of(&plan, false));
        assert!(k3.iter().all(|(id, k)| k != &k1[id]));
    }

    #[test]
    fn scenes_trained_on_every_file_are_skipped_unless_forced() {
        let t = tempfile::tempdir().unwrap();
        let d = t.path();
        let plan = setup(d, "keep_last = 1\n");
        let out = d.join("out");
        let mut c = HashCache::default();
        let g = build(&plan, &out, &d.join("bin"), false, &mut c).unwrap();
        // what publish records
        let mut ing = Ingested::default();
        for (f, h) in &g.inputs["a"] {
            ing.files.insert(f.clone(), h.clone());
        }
        std::fs::create_dir_all(out.join("scenes/a")).unwrap();
        std::fs::write(out.join("scenes/a/ingested.json"), serde_json::to_string(&ing).unwrap()).unwrap();
        let g = build(&plan, &out, &d.join("bin"), false, &mut c).unwrap();
        assert_eq!(g.skipped.len(), 1, "{:?}", g.skipped);
        assert!(g.skipped[0].reason.contains("nothing new"));
        assert!(g.steps.iter().all(|s| s.scene == "b"));
        let g = build(&plan, &out, &d.join("bin"), true, &mut c).unwrap();
        assert!(g.skipped.is_empty() && g.steps.len() == 20);
        // keep_last: only the newest file
        std::fs::write(d.join("boxes/a/h0.csv"), "older").unwrap();
        std::fs::write(d.join("boxes/a/h9.csv"), "newest").unwrap();
        let files = scene_files(&plan.file.scenes[0]).unwrap();
        assert_eq!(files, vec![d.join("boxes/a/h9.csv")]);
    }
}
