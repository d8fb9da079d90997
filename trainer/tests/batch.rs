//! `vibe-train batch` end to end with real components: a plan of two scenes × two algorithms ×
//! two seeds, run by the local executor and, where Slurm is installed (always under `CI=true`,
//! which `scripts/setup` provides), by a single-node Slurm cluster started in a temporary
//! folder for this test. Checks every output, that unchanged steps are skipped, that only new
//! hourly files retrain a scene (never a `.partial`), that a training job killed mid-run resumes
//! from its checkpoint without redoing the others, and that both executors give bit-identical
//! policies for the same seeds.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_vibe-train");

fn vt(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

fn ok(args: &[&str]) -> String {
    let o = vt(args);
    let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "vibe-train {args:?} failed:\n{out}\n{err}");
    format!("{out}{err}")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Two scenes (the built-in roundabout with two traffic seeds), one hourly file each, a
/// `.partial` hour beside scene a's, a tiny training budget.
fn workspace(d: &Path) -> PathBuf {
    for (scene, seed) in [("s1", "1"), ("s2", "2"), ("s3", "3")] {
        ok(&["scene", "builtin", "--out", s(&d.join(scene)), "--minutes", "2", "--seed", seed]);
    }
    for (b, scene) in [("a", "s1"), ("b", "s2")] {
        std::fs::create_dir_all(d.join("boxes").join(b)).unwrap();
        std::fs::copy(d.join(scene).join("trajectories.csv"), d.join("boxes").join(b).join("trajectories-1-h0001.csv"))
            .unwrap();
    }
    std::fs::write(d.join("boxes/a/trajectories-1-h0002.csv.partial"), "timestamp_ms,half a line").unwrap();
    std::fs::write(
        d.join("tiny.toml"),
        "[run]\ninteractions_per_epoch = 128\ncheckpoint_every = 1\nmax_expert_pairs = 2000\n",
    )
    .unwrap();
    let plan = d.join("nightly.toml");
    std::fs::write(
        &plan,
        r#"out = "out-local"
[[scene]]
name = "a"
map = "s1/scene.geojson"
camera = "s1/camera.toml"
trajectories = "boxes/a"
[[scene]]
name = "b"
map = "s2/scene.geojson"
trajectories = "boxes/b/trajectories-*"
[train]
algorithms = ["bc", "gail"]
seeds = [1, 2]
epochs = 3
bc_epochs = 40
config = "tiny.toml"
[eval]
window = 150
max_snapshots = 3
[slurm]
mem = "400M"
time_train = "00:10:00"
time_other = "00:10:00"
"#,
    )
    .unwrap();
    plan
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

/// Every step's done record, by step id, for the steps of `g` (a graph.json).
fn done_records(g: &serde_json::Value) -> std::collections::BTreeMap<String, serde_json::Value> {
    let mut m = std::collections::BTreeMap::new();
    for st in g["steps"].as_array().unwrap() {
        let dir = PathBuf::from(st["dir"].as_str().unwrap());
        let rec = dir.join(".vibe-step/done.json");
        if rec.exists() {
            m.insert(st["id"].as_str().unwrap().to_owned(), json(&rec));
        }
    }
    m
}

fn graph(out: &Path) -> serde_json::Value {
    json(&out.join("batch/graph.json"))
}

/// The outputs a finished plan must have (the latest run's steps: `scenes` of them, the others
/// done earlier).
fn check_outputs(out: &Path, scenes: &[&str]) {
    let g = graph(out);
    let steps = g["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 10 * scenes.len(), "per scene: prepare, 4 trains, 2 evals, report, export, publish");
    assert_eq!(done_records(&g).len(), steps.len(), "every step done");
    for st in steps {
        let dir = PathBuf::from(st["dir"].as_str().unwrap());
        let want: &[&str] = match st["kind"].as_str().unwrap() {
            "prepare" => &["train.csv", "validation.csv", "test.csv", "prepare_summary.json"],
            "train" => &["policy.ot", "metrics.jsonl", "summary.json", "checkpoint/state.json"],
            "eval-validation" | "eval-test" => &["eval.json", "eval.md"],
            "report" => &["report.html"],
            "export" => &["policy.onnx", "policy.json"],
            "publish" => &["policy.onnx", "policy.json", "ingested.json", "latest.json"],
            k => panic!("unexpected step kind {k}"),
        };
        for f in want {
            assert!(dir.join(f).is_file(), "{}: no {f}", st["id"]);
        }
    }
    for scene in ["a", "b"] {
        let ing = json(&out.join("scenes").join(scene).join("ingested.json"));
        let files: Vec<&String> = ing["files"].as_object().unwrap().keys().collect();
        assert_eq!(files.len(), 1, "{scene}: {files:?}");
        assert!(files[0].ends_with("trajectories-1-h0001.csv"), "{files:?}");
    }
    let index = std::fs::read_to_string(out.join("index.html")).unwrap();
    for link in ["scenes/a/policy.onnx", "scenes/b/policy.onnx", "report.html"] {
        assert!(index.contains(link), "index.html lacks {link}");
    }
    assert!(
        !index.contains("class=\"failed\"") && !index.contains("class=\"interrupted\""),
        "index.html reports a failure"
    );
}

/// The policies (weights and exports) of every training run and scene, by store path.
fn policies(out: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let mut m = std::collections::BTreeMap::new();
    for e in std::fs::read_dir(out.join("store")).unwrap() {
        let dir = e.unwrap().path();
        for f in ["policy.ot", "policy.onnx"] {
            if dir.join(f).exists() {
                let name = format!("{}/{f}", dir.file_name().unwrap().to_string_lossy());
                m.insert(name, std::fs::read(dir.join(f)).unwrap());
            }
        }
    }
    m
}

#[test]
fn the_nightly_batch_locally_and_on_a_slurm_cluster() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let plan = workspace(d);
    let local = d.join("out-local");

    // the plan documents itself and refuses a bad key with its line
    let example = ok(&["batch", "--example-plan"]);
    assert!(example.contains("[[scene]]") && example.contains("[slurm]"));
    let bad = d.join("bad.toml");
    std::fs::write(&bad, std::fs::read_to_string(&plan).unwrap().replace("bc_epochs", "bc_epoch")).unwrap();
    let o = vt(&["batch", "run", "--plan", s(&bad)]);
    let err = String::from_utf8_lossy(&o.stderr);
    let line = std::fs::read_to_string(&plan).unwrap().lines().position(|l| l.starts_with("bc_epochs")).unwrap() + 1;
    assert!(
        !o.status.success()
            && err.contains("bad.toml")
            && err.contains("train.bc_epoch")
            && err.contains(&format!("bad.toml:{line}:")),
        "{err}"
    );

    // 1. the local executor runs everything
    let t0 = Instant::now();
    let text = ok(&["batch", "run", "--plan", s(&plan)]);
    assert!(text.contains("20 ran, 0 done before, 0 failed"), "{text}");
    eprintln!("local run: {:.1} s", t0.elapsed().as_secs_f64());
    check_outputs(&local, &["a", "b"]);
    let local_policies = policies(&local);
    let status = ok(&["batch", "status", "--plan", s(&plan)]);
    assert_eq!(status.lines().filter(|l| l.contains("| done |")).count(), 20, "{status}");

    // 2. nothing new: both scenes skipped, nothing rerun; --force finds every step done
    let before = done_records(&graph(&local));
    let text = ok(&["batch", "run", "--plan", s(&plan)]);
    assert!(
        text.contains("scene a skipped: nothing new")
            && text.contains("scene b skipped")
            && text.contains("nothing to do"),
        "{text}"
    );
    let text = ok(&["batch", "run", "--plan", s(&plan), "--force"]);
    assert!(text.contains("0 ran, 20 done before"), "{text}");
    assert_eq!(done_records(&graph(&local)), before, "a skipped step was redone");

    // 3. a new hour for scene a (and a changed .partial): scene a alone is trained again
    std::fs::copy(d.join("s3/trajectories.csv"), d.join("boxes/a/trajectories-1-h0002.csv")).unwrap();
    std::fs::write(d.join("boxes/a/trajectories-1-h0003.csv.partial"), "timestamp_ms,still being written").unwrap();
    let text = ok(&["batch", "run", "--plan", s(&plan)]);
    assert!(text.contains("scene b skipped: nothing new") && text.contains("10 ran, 0 done before"), "{text}");
    let ing = json(&local.join("scenes/a/ingested.json"));
    assert_eq!(ing["files"].as_object().unwrap().len(), 2, "{ing}");
    let g = graph(&local);
    assert_eq!(g["steps"].as_array().unwrap().len(), 10, "graph.json holds the run's steps (scene a's)");
    assert_eq!(done_records(&g).len(), 10);
    assert!(g["steps"].as_array().unwrap().iter().all(|st| st["scene"] == "a"));
    // back to the plan's first state for the comparison below
    std::fs::remove_file(d.join("boxes/a/trajectories-1-h0002.csv")).unwrap();

    slurm::run(d, &plan, &local_policies);
}

mod slurm {
    use super::*;

    /// The test's own cluster: started in `dir`, stopped when dropped, whatever happened.
    struct Cluster {
        script: PathBuf,
        dir: PathBuf,
        conf: PathBuf,
    }

    impl Cluster {
        fn start(dir: &Path) -> Option<Self> {
            let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scripts/slurm/local-cluster");
            let have = Command::new("sh")
                .args(["-c", "command -v slurmctld && command -v slurmd && command -v munged"])
                .output();
            if !have.is_ok_and(|o| o.status.success()) {
                if vibe_shared::testdata::in_ci() {
                    panic!("CI=true: Slurm (slurmctld, slurmd, munged) is not installed; scripts/setup installs it");
                }
                eprintln!(
                    "skipped the Slurm part: slurmctld / slurmd / munged not installed (scripts/setup installs them)"
                );
                return None;
            }
            let c = Self { script, dir: dir.to_path_buf(), conf: dir.join("slurm.conf") };
            let o = Command::new(&c.script).args(["start", s(dir)]).output().unwrap();
            assert!(
                o.status.success(),
                "the test cluster did not start:\n{}\n{}",
                String::from_utf8_lossy(&o.stdout),
                String::from_utf8_lossy(&o.stderr)
            );
            Some(c)
        }

        fn vt(&self, args: &[&str]) -> Output {
            Command::new(BIN).args(args).env("SLURM_CONF", &self.conf).output().unwrap()
        }

        fn ok(&self, args: &[&str]) -> String {
            let o = self.vt(args);
            let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
            assert!(o.status.success(), "vibe-train {args:?} failed:\n{out}\n{err}\n{}", self.logs());
            format!("{out}{err}")
        }

        fn logs(&self) -> String {
            let mut t = String::new();
            for f in ["log/slurmctld.log", "log/slurmd.log"] {
                let text = std::fs::read_to_string(self.dir.join(f)).unwrap_or_default();
                let tail: Vec<&str> = text.lines().rev().take(15).collect();
                t += &format!("--- {f} (last lines)\n{}\n", tail.into_iter().rev().collect::<Vec<_>>().join("\n"));
            }
            t
        }

        fn scancel(&self, job: &str) {
            let o = Command::new("scancel").arg(job).env("SLURM_CONF", &self.conf).output().unwrap();
            assert!(o.status.success(), "scancel {job}: {}", String::from_utf8_lossy(&o.stderr));
        }
    }

    impl Drop for Cluster {
        fn drop(&mut self) {
            let _ = Command::new(&self.script).args(["stop", s(&self.dir)]).status();
        }
    }

    pub fn run(d: &Path, plan: &Path, local: &std::collections::BTreeMap<String, Vec<u8>>) {
        let Some(cluster) = Cluster::start(&d.join("slurm")) else { return };
        let out = d.join("out-slurm");
        let text = cluster.ok(&["batch", "run", "--plan", s(plan), "--executor", "slurm", "--out", s(&out)]);
        assert!(text.contains("(array of 2)"), "seeds are job arrays: {text}");
        // run again while the jobs are queued: nothing is submitted twice
        let again = cluster.ok(&["batch", "run", "--plan", s(plan), "--executor", "slurm", "--out", s(&out)]);
        assert!(again.contains("batch: 0 Slurm jobs submitted"), "{again}");

        // kill scene a's BC seed 1 job mid-run, after a checkpoint and before its end
        let g = json(&out.join("batch/graph.json"));
        let victim = g["steps"].as_array().unwrap().iter().find(|st| st["id"] == "a/train-bc-s1").unwrap().clone();
        let vdir = PathBuf::from(victim["dir"].as_str().unwrap());
        let t0 = Instant::now();
        let job = loop {
            assert!(
                t0.elapsed() < Duration::from_secs(300),
                "a/train-bc-s1 never reached a checkpoint\n{}",
                cluster.logs()
            );
            let epoch = std::fs::read_to_string(vdir.join("checkpoint/state.json"))
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .and_then(|v| v["epoch"].as_u64());
            let running = std::fs::read_to_string(vdir.join(".vibe-step/running.json")).ok();
            if let (Some(e), Some(r)) = (epoch, running) {
                if (2..20).contains(&e) {
                    let r: serde_json::Value = serde_json::from_str(&r).unwrap();
                    break r["job"].as_str().unwrap().to_owned();
                }
            }
            assert!(!vdir.join(".vibe-step/done.json").exists(), "a/train-bc-s1 finished before it could be killed");
            std::thread::sleep(Duration::from_millis(20));
        };
        cluster.scancel(&job);
        // the queue drains: the victim's dependants are cancelled, the rest finish
        let t0 = Instant::now();
        while cluster
            .vt(&["batch", "status", "--out", s(&out)])
            .stdout
            .windows(9)
            .any(|w| w == b"| running" || w == b"| pending")
        {
            assert!(t0.elapsed() < Duration::from_secs(600), "the Slurm run did not drain\n{}", cluster.logs());
            let q = Command::new("squeue").arg("-h").env("SLURM_CONF", &cluster.conf).output().unwrap();
            if q.stdout.is_empty() {
                break;
            }
            std::thread::sleep(Duration::from_millis(500));
        }
        let status = cluster.ok(&["batch", "status", "--out", s(&out)]);
        assert!(status.contains("| a/train-bc-s1 | interrupted |"), "{status}");
        assert!(!status.contains("| a/publish | done |"), "{status}");
        assert!(status.contains("| b/publish | done |"), "scene b does not need the victim: {status}");
        let first = graph(&out);
        let before = done_records(&first);

        // the rerun finishes the victim from its checkpoint and redoes nothing else
        let text = cluster.ok(&[
            "batch",
            "run",
            "--plan",
            s(plan),
            "--executor",
            "slurm",
            "--out",
            s(&out),
            "--wait",
            "--timeout",
            "600",
        ]);
        assert!(text.contains("Slurm jobs finished"), "{text}");
        // scene b was published by the first run: nothing new for it
        assert!(text.contains("scene b skipped: nothing new"), "{text}");
        check_outputs(&out, &["a"]);
        let after = done_records(&first);
        for (id, rec) in &before {
            assert_eq!(after.get(id), Some(rec), "{id} was redone");
        }
        let resumed = after["a/train-bc-s1"]["resumed_from_epoch"].as_u64();
        assert!(resumed.is_some_and(|e| e >= 2), "the victim did not resume: {}", after["a/train-bc-s1"]);
        assert!(after.values().all(|r| r["job"].is_string()), "every step ran under Slurm");

        // the same files as the local executor's: bit-identical policies for the same seeds
        let (l, r) = (local, policies(&out));
        assert_eq!(l.len(), 18, "8 runs' weights and ONNX files, 2 exports: {:?}", l.keys().collect::<Vec<_>>());
        assert_eq!(l.keys().collect::<Vec<_>>(), r.keys().collect::<Vec<_>>(), "different steps (keys)");
        for (k, v) in l {
            assert!(r[k] == *v, "{k} differs between the local and the Slurm executor");
        }
    }
}
