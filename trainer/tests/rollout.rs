//! `vibe-train rollout` on a window cut from the built-in expert traffic: the same track ids on
//! the same frames as the window, whatever the policy.

use std::collections::BTreeSet;
use vibe_shared::formats::trajectory::{read_trajectories, write_trajectories, TrajectoryTable};
use vibe_trainer::eval::cli::{run_rollout, RolloutArgs};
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
            out: out.clone(),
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
        out: dir.path().join("x.csv"),
    };
    let e = format!("{:#}", run_rollout(&a).unwrap_err());
    assert!(e.contains("bad.csv"), "{e}");
    let a = RolloutArgs {
        scene: dir.path().join("scene.geojson"),
        window,
        policy: dir.path().join("nope").display().to_string(),
        seed: None,
        after_goal: AfterGoal::Leave,
        out: dir.path().join("x.csv"),
    };
    let e = format!("{:#}", run_rollout(&a).unwrap_err());
    assert!(e.contains("nope") && !e.contains('\n'), "{e}");
}
