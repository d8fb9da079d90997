//! `vibe-train report` as a user meets it: real run folders from `vibe-train train`, the page and
//! its figures written, and a broken run folder stopping with one line that names the file and
//! the line.

use std::path::Path;
use std::process::{Command, Output};

fn vibe(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vibe-train")).args(args).output().unwrap()
}

fn ok(out: &Output) -> String {
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    text
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn report_from_train_runs_and_a_clear_error_for_a_broken_one() {
    let dir = tempfile::tempdir().unwrap();
    let scene_dir = dir.path().join("scene");
    ok(&vibe(&["scene", "builtin", "--out", s(&scene_dir), "--minutes", "1.5", "--seed", "3"]));
    let config = dir.path().join("small.toml");
    std::fs::write(
        &config,
        "[run]\nepochs = 3\ninteractions_per_epoch = 128\nenvs = 4\nmax_expert_pairs = 1000\n[ppo]\nminibatch = 64\n",
    )
    .unwrap();
    let runs = dir.path().join("runs");
    let (scene, data) = (scene_dir.join("scene.geojson"), scene_dir.join("trajectories.csv"));
    for (alg, seed) in [("gail", "1"), ("gail", "2"), ("bc", "1")] {
        let out = runs.join(format!("{alg}_s{seed}"));
        ok(&vibe(&[
            "train",
            "--algo",
            alg,
            "--seed",
            seed,
            "--scene",
            s(&scene),
            "--train",
            s(&data),
            "--config",
            s(&config),
            "--out",
            s(&out),
        ]));
    }

    let report = dir.path().join("report");
    let text =
        ok(&vibe(&["report", "--runs", s(&runs), "--scene", s(&scene), "--data", s(&data), "--out", s(&report)]));
    assert!(text.contains("report.html"), "{text}");
    let html = std::fs::read_to_string(report.join("report.html")).unwrap();
    for png in ["curve_mean_reward.png", "curve_bc_mse.png", "traces.png", "bars_closed_loop.png"] {
        assert!(html.contains(&format!("src=\"{png}\"")), "{png} not on the page");
        assert!(std::fs::metadata(report.join(png)).unwrap().len() > 2000, "{png}");
    }
    assert!(html.contains("<pre>") && html.contains(" report --runs "), "the command line is on the page");
    assert!(html.contains("<td>gail</td><td>1, 2</td><td>3, 3</td>"), "{html}");

    // A truncated line in one run: one line on stderr naming file:line, exit status 1.
    let metrics = runs.join("gail_s2").join("metrics.jsonl");
    let good = std::fs::read_to_string(&metrics).unwrap();
    let cut: Vec<&str> = good.lines().collect();
    std::fs::write(&metrics, format!("{}\n{}\n{{\"epoch\": 2, ", cut[0], cut[1])).unwrap();
    let out = vibe(&["report", "--runs", s(&runs), "--out", s(&report)]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(&format!("{}:3:", metrics.display())), "{err}");

    // --runs is required.
    assert!(!vibe(&["report", "--out", s(&report)]).status.success());
}
