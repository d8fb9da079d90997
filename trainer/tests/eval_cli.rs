//! `vibe-train eval` and `vibe-train rollout` as a user meets them: a tiny BC run on the built-in
//! roundabout, model selection on a validation file, eval.json / eval.md / rollouts, and one
//! clear line for bad input.

use std::path::Path;
use std::process::Command;

fn run(bin: &str, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(bin).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn eval_and_rollout_from_the_command_line() {
    let bin = env!("CARGO_BIN_EXE_vibe-train");
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let b = d.join("b");
    let (ok, _, err) = run(bin, &["scene", "builtin", "--out", s(&b), "--minutes", "1.2", "--seed", "2"]);
    assert!(ok, "{err}");
    let scene = b.join("scene.geojson");
    let data = b.join("trajectories.csv");
    let cfg = d.join("cfg.toml");
    std::fs::write(
        &cfg,
        "[run]\nepochs = 2\ninteractions_per_epoch = 64\ncheckpoint_every = 1\nmax_expert_pairs = 2000\n",
    )
    .unwrap();
    let runs = d.join("run");
    let (ok, _, err) = run(
        bin,
        &["train", "--algo", "bc", "--scene", s(&scene), "--train", s(&data), "--config", s(&cfg), "--out", s(&runs)],
    );
    assert!(ok, "{err}");

    let out = d.join("eval");
    // a rollout left by an earlier evaluation in the same folder must not stand beside this one's
    std::fs::create_dir_all(out.join("rollouts")).unwrap();
    std::fs::write(out.join("rollouts/r07-old-run_w000.csv"), "stale").unwrap();
    let (ok, stdout, err) = run(
        bin,
        &[
            "eval",
            "--scene",
            s(&scene),
            "--test",
            s(&data),
            "--val",
            s(&data),
            "--run",
            s(&runs),
            "--run",
            "builtin:expert",
            "--window",
            "350",
            "--seeds",
            "1,2",
            "--out",
            s(&out),
        ],
    );
    assert!(ok, "{err}");
    assert!(!out.join("rollouts/r07-old-run_w000.csv").exists(), "a stale rollout was kept");
    assert!(stdout.contains("| *real-data floor* (alternate-windows, 1 pairs) |"), "{stdout}");
    let md = std::fs::read_to_string(out.join("eval.md")).unwrap();
    assert!(md.contains("| bc seed 1 |") && md.contains("| expert |") && md.contains("JSD vel-occ"), "{md}");
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).unwrap()).unwrap();
    assert_eq!(j["version"], 1);
    assert_eq!(j["windows"].as_array().unwrap().len(), 2);
    assert_eq!(j["eval_seeds"], serde_json::json!([1, 2]));
    let r = &j["runs"][0];
    // the report reads it (the schema both sides agree on)
    vibe_trainer::report::eval::read_eval(&out).unwrap();
    assert!(r["selection"]["candidates"][0]["jsd_speed"].is_number());
    // two seeds draw different actions from the policy's Gaussian
    let w = &r["per_window"];
    assert_eq!((w[0]["eval_seed"].as_u64(), w[1]["eval_seed"].as_u64()), (Some(1), Some(2)));
    assert_ne!(w[0]["metrics"]["jsd_speed"], w[1]["metrics"]["jsd_speed"]);
    assert_eq!((r["algorithm"].as_str(), r["seed"].as_u64()), (Some("bc"), Some(1)));
    let sel = r["selected_epoch"].as_u64().unwrap();
    assert!((1..=2).contains(&sel), "{sel}");
    assert_eq!(r["selection"]["candidates"].as_array().unwrap().len(), 2);
    assert!(r["policy"].as_str().unwrap().ends_with(&format!("policy_e{sel:05}.ot")));
    for key in ["jsd_speed", "jsd_occupancy", "jsd_joint", "realism", "collision_rate", "goal_failure_rate"] {
        assert_eq!(r["metrics"][key]["n"], 4, "{key}"); // 2 windows × 2 seeds
        assert!(j["floor"]["metrics"][key].is_object(), "{key}");
    }
    assert!(j["runs"][1]["metrics"]["jsd_joint"]["mean"].as_f64().unwrap() < 1e-9);
    let csv = out.join(r["per_window"][1]["rollout_csv"].as_str().unwrap());
    let t = vibe_shared::formats::trajectory::read_trajectories(&csv).unwrap();
    assert!(t.rows.iter().all(|row| row.extra[2] == format!("bc-s1-e{sel:05}")));

    // rollout of a window with the run's final policy: the window's track ids and frames
    // a window of 300 frames cut from the data (tracks present at its start enter there)
    let all = vibe_shared::formats::trajectory::read_trajectories(&data).unwrap();
    let first = all.points().map(|p| p.frame_id).min().unwrap();
    let cut: Vec<_> = all.points().filter(|p| p.frame_id < first + 300).copied().collect();
    let window = d.join("window.csv");
    vibe_shared::formats::trajectory::write_trajectories(
        &window,
        &vibe_shared::formats::trajectory::TrajectoryTable::from_points(cut),
    )
    .unwrap();
    let rolled = d.join("rolled.csv");
    let (ok, stdout, err) =
        run(bin, &["rollout", "--scene", s(&scene), "--window", s(&window), "--policy", s(&runs), "--out", s(&rolled)]);
    assert!(ok, "{err}");
    assert!(stdout.contains("vehicles driven"), "{stdout}");
    let keys = |p: &Path| {
        let t = vibe_shared::formats::trajectory::read_trajectories(p).unwrap();
        t.points().map(|p| (p.track_id, p.frame_id)).collect::<std::collections::BTreeSet<_>>()
    };
    // a car that reaches its goal early leaves there: a subset of the window's rows
    assert!(keys(&rolled).is_subset(&keys(&window)));
    // kept until its recorded last frame (--after-goal stay): exactly the window's rows
    let stayed = d.join("stayed.csv");
    let (ok, _, err) = run(
        bin,
        &[
            "rollout",
            "--scene",
            s(&scene),
            "--window",
            s(&window),
            "--policy",
            s(&runs),
            "--after-goal",
            "stay",
            "--out",
            s(&stayed),
        ],
    );
    assert!(ok, "{err}");
    assert_eq!(keys(&stayed), keys(&window));

    // bad input: one line naming the file
    let missing = d.join("no-such-run");
    let (ok, _, err) =
        run(bin, &["eval", "--scene", s(&scene), "--test", s(&data), "--run", s(&missing), "--out", s(&out)]);
    assert!(!ok);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("no-such-run"), "{err}");
    let bad = d.join("bad.csv");
    std::fs::write(&bad, "track_id,frame_id,timestamp_ms\n1,2,3\n").unwrap();
    let (ok, _, err) =
        run(bin, &["eval", "--scene", s(&scene), "--test", s(&bad), "--run", "builtin:zero", "--out", s(&out)]);
    assert!(!ok);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("bad.csv"), "{err}");
    let broken = d.join("broken.ot");
    std::fs::write(&broken, b"not a libtorch file").unwrap();
    std::fs::copy(&broken, runs.join("snapshots").join("broken.ot")).unwrap();
    let broken = runs.join("snapshots").join("broken.ot");
    let (ok, _, err) = run(
        bin,
        &["rollout", "--scene", s(&scene), "--window", s(&window), "--policy", s(&broken), "--out", s(&rolled)],
    );
    assert!(!ok && err.contains("broken.ot") && err.trim().lines().count() == 1, "{err}");
    let onnx = runs.join("policy.onnx");
    let (ok, _, err) =
        run(bin, &["rollout", "--scene", s(&scene), "--window", s(&window), "--policy", s(&onnx), "--out", s(&rolled)]);
    assert!(!ok && err.contains("policy.onnx") && err.trim().lines().count() == 1, "{err}");
}
