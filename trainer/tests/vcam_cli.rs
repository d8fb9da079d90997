//! `vibe-train vcam` as a user meets it: the built-in scene's files in, detections and ground
//! truth out, the same seed giving the same bytes, and bad input refused in one line.

use std::path::Path;
use std::process::{Command, Output};

fn vibe_train(args: &[&str], paths: &[(&str, &Path)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vibe-train"));
    c.args(args);
    for (flag, p) in paths {
        c.arg(flag).arg(p);
    }
    c.output().unwrap()
}

fn one_line_error(out: &Output) -> String {
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn vcam_writes_detections_and_ground_truth_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene");
    let out = vibe_train(&["scene", "builtin", "--minutes", "0.5", "--seed", "2"], &[("--out", &scene)]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (traffic, camera) = (scene.join("trajectories.csv"), scene.join("camera.toml"));
    let (det, gt, det2) = (dir.path().join("det.txt"), dir.path().join("gt.txt"), dir.path().join("det2.txt"));

    let inputs = [("--traffic", traffic.as_path()), ("--camera", camera.as_path())];
    let run = |extra: &[&str], outs: &[(&str, &Path)]| {
        let mut paths = inputs.to_vec();
        paths.extend_from_slice(outs);
        vibe_train(&[&["vcam"], extra].concat(), &paths)
    };
    let out = run(&["--seed", "3"], &[("--out", &det), ("--gt", &gt)]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("false positives") && text.contains("occluded"), "{text}");
    let rows = std::fs::read_to_string(&det).unwrap();
    assert!(rows.lines().count() > 100);
    assert!(rows.lines().all(|l| l.split(',').nth(1) == Some("-1") && l.split(',').count() == 10), "{rows}");
    let truth = std::fs::read_to_string(&gt).unwrap();
    assert!(truth.lines().all(|l| l.split(',').nth(1).is_some_and(|id| id.parse::<u32>().is_ok())));

    // same seed, same bytes; another seed, other detections; --no-faults: one row per gt row
    let out = run(&["--seed", "3"], &[("--out", &det2)]);
    assert!(out.status.success());
    assert_eq!(std::fs::read(&det).unwrap(), std::fs::read(&det2).unwrap());
    let out = run(&["--seed", "4"], &[("--out", &det2)]);
    assert!(out.status.success());
    assert_ne!(std::fs::read(&det).unwrap(), std::fs::read(&det2).unwrap());
    let out = run(&["--no-faults"], &[("--out", &det2)]);
    assert!(out.status.success());
    assert_eq!(std::fs::read_to_string(&det2).unwrap().lines().count(), truth.lines().count());

    // bad input: one line naming the file or the setting, no panic
    let err = one_line_error(&run(&["--miss-rate", "1.5"], &[("--out", &det2)]));
    assert!(err.contains("miss rate"), "{err}");
    let bad = dir.path().join("bad_camera.toml");
    std::fs::write(&bad, "[image]\nwidth = -3\n").unwrap();
    let out = vibe_train(&["vcam"], &[("--traffic", &traffic), ("--camera", &bad), ("--out", &det2)]);
    assert!(one_line_error(&out).contains("bad_camera.toml"));
    let missing = dir.path().join("missing.csv");
    let out = vibe_train(&["vcam"], &[("--traffic", &missing), ("--camera", &camera), ("--out", &det2)]);
    assert!(one_line_error(&out).contains("missing.csv"));
}
