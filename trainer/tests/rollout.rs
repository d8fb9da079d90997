//! `vibe-train rollout` on a window cut from the built-in expert traffic: the same track ids on
//! the same frames as the window, whatever the policy.

use std::collections::BTreeSet;
use vibe_shared::formats::trajectory::{read_trajectories, write_trajectories, TrajectoryTable};
use vibe_trainer::cli::eval::{run_rollout, RolloutArgs};
use vibe_trainer::eval::protocol::AfterGoal;
use vibe_trainer::synth::expert::{simulate, ExpertConfig};

#[test]
fn rollout_keeps_the_windows_tracks_and_frames() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene.geojson");
    vibe_shared::formats::scene::write_scene(&scene, &vibe_trainer::synth::builtin::scene()).unwrap();
    let pts = simulate(ExpertConfig { seed: 5, duration_s: 40.0, ..Default::default() }).unwrap();
    // a window cut out of the middle: tracks present at its start enter there
    let cut: Vec<_> = pts.into_iter().filter(|p| (150..450).contains(&p.frame_id)).collect();
    let window = dir.path().join("window.csv");
    write_trajectories(&window, &TrajectoryTable::from_points(cut.clone())).unwrap();
    let keys = |t: &TrajectoryTable| t.points().map(|p| (p.track_id, p.frame_id)).collect::<BTreeSet<_>>();
    let want = keys(&TrajectoryTable::from_points(cut.clone()));
    for policy in ["builtin:expert", "builtin:zero"] {
        let out = dir.path().join(format!("{}.csv", &policy[8..]));
        let a = RolloutArgs {
            scene: scene.clone(),
            window: window.clone(),
            policy: policy.into(),
            seed: None,
            after_goal: AfterGoal::Leave,
            from: None,
            out: Some(out.clone()),
        };
        run_rollout(&a).unwrap();
        let t = read_trajectories(&out).unwrap();
        assert_eq!(keys(&t), want, "{policy}");
        assert!(t.rows.iter().all(|r| r.extra[1] == "150"));
        let driven = t.rows.iter().filter(|r| r.extra[0] == "1").count();
        assert!(driven > 0 && driven < t.rows.len(), "{policy}: {driven} of {}", t.rows.len());
        if policy == "builtin:expert" {
            // replaying the window reproduces it
            for r in &t.rows {
                let p = cut.iter().find(|p| (p.track_id, p.frame_id) == (r.point.track_id, r.point.frame_id)).unwrap();
                assert!((p.x - r.point.x).abs() < 1e-6 && (p.y - r.point.y).abs() < 1e-6);
            }
        }
    }
    // bad input: one clear error naming the file
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "track_id,frame_id\n1,2\n").unwrap();
    let a = RolloutArgs {
        scene,
        window: bad.clone(),
        policy: "builtin:expert".into(),
        seed: None,
        after_goal: AfterGoal::Leave,
        from: None,
        out: Some(dir.path().join("x.csv")),
    };
    let e = format!("{:#}", run_rollout(&a).unwrap_err());
    assert!(e.contains("bad.csv"), "{e}");
    let a = RolloutArgs {
        scene: dir.path().join("scene.geojson"),
        window,
        policy: dir.path().join("nope").display().to_string(),
        seed: None,
        after_goal: AfterGoal::Leave,
        from: None,
        out: Some(dir.path().join("x.csv")),
    };
    let e = format!("{:#}", run_rollout(&a).unwrap_err());
    assert!(e.contains("nope") && !e.contains('\n'), "{e}");
}

/// Trajectories simulated elsewhere (`--from`) are scored by the rule the simulator scores its
/// own: scoring a rollout's own rows gives its counts back; a bad `controlled` field names the line.
#[test]
fn rollout_scores_trajectories_made_elsewhere() {
    use std::sync::Arc;
    use vibe_trainer::eval::protocol::{score_rows, simulate as roll, ConstantVelocityDriver, LinearDriver};
    use vibe_trainer::sim::record::Recording;
    use vibe_trainer::sim::world::{SceneIndex, SimConfig};
    let dir = tempfile::tempdir().unwrap();
    let pts = simulate(ExpertConfig { seed: 8, duration_s: 60.0, ..Default::default() }).unwrap();
    let scene = Arc::new(SceneIndex::new(vibe_trainer::synth::builtin::scene(), Default::default()).unwrap());
    let rec = Arc::new(Recording::new(&pts).unwrap());
    let cfg = SimConfig::default();
    for driver in
        [&mut ConstantVelocityDriver::default() as &mut dyn vibe_trainer::eval::protocol::Driver, &mut LinearDriver]
    {
        let r = roll(&scene, &rec, cfg, AfterGoal::Leave, rec.first_frame, rec.frames(), driver).unwrap();
        let s = score_rows(&scene, &rec, cfg, &r.points, &r.controlled).unwrap();
        assert_eq!((s.driven, s.finished, s.failed), (r.driven, r.finished, r.failed), "{}", driver.label());
        assert!(r.driven > 5 && r.finished > 0);
    }
    // through the command line, and a bad file
    let scene_file = dir.path().join("scene.geojson");
    vibe_shared::formats::scene::write_scene(&scene_file, &vibe_trainer::synth::builtin::scene()).unwrap();
    let window = dir.path().join("window.csv");
    write_trajectories(&window, &TrajectoryTable::from_points(pts)).unwrap();
    let out = dir.path().join("cv.csv");
    let args = |from: Option<std::path::PathBuf>, out: Option<std::path::PathBuf>| RolloutArgs {
        scene: scene_file.clone(),
        window: window.clone(),
        policy: "builtin:cv".into(),
        seed: None,
        after_goal: AfterGoal::Leave,
        from,
        out,
    };
    run_rollout(&args(None, Some(out.clone()))).unwrap();
    run_rollout(&args(Some(out.clone()), None)).unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    let mut fields: Vec<&str> = lines[3].split(',').collect();
    assert_eq!(lines[0].split(',').nth(11), Some("controlled"));
    fields[11] = "yes";
    let broken = fields.join(",");
    lines[3] = &broken;
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, lines.join("\n")).unwrap();
    let e = format!("{:#}", run_rollout(&args(Some(bad), None)).unwrap_err());
    assert!(e.contains("bad.csv:4: field `controlled`"), "{e}");
}
