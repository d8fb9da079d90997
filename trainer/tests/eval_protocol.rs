//! The evaluation protocol on the built-in roundabout's expert traffic: replaying the expert
//! scores at (or under) the real-data floor with no collisions, a do-nothing policy fails the
//! speed metric — so the metrics can fail.

use std::sync::Arc;
use vibe_trainer::eval::protocol::{simulate as roll, stats, AfterGoal, DriverSpec, ExpertDriver, LinearDriver, Split};
use vibe_trainer::sim::record::Recording;
use vibe_trainer::sim::world::{SceneIndex, SimConfig};
use vibe_trainer::synth::expert::{simulate, ExpertConfig};

fn split(window: usize, seconds: f64) -> Split {
    let pts = simulate(ExpertConfig { seed: 3, duration_s: seconds, ..Default::default() }).unwrap();
    let scene = Arc::new(SceneIndex::new(vibe_trainer::synth::builtin::scene(), Default::default()).unwrap());
    let rec = Arc::new(
        Recording::with_checks(&pts, Default::default(), Some((&scene.grid, scene.offroad_tolerance_m))).unwrap(),
    );
    Split::new(scene, rec, window)
}

#[test]
fn expert_replay_is_at_the_floor_and_doing_nothing_fails() {
    let s = split(300, 90.0);
    assert_eq!(s.windows.len(), 4, "{:?}", s.windows);
    assert!(s.windows.iter().all(|w| w.steps == 300));
    let cfg = SimConfig { end_on_collision: false, ..Default::default() };
    let dir = tempfile::tempdir().unwrap();
    let expert = s
        .evaluate(&s.scene, &DriverSpec::Expert, cfg, AfterGoal::Leave, &[None], Some((dir.path(), "expert")))
        .unwrap();
    let zero = s.evaluate(&s.scene, &DriverSpec::Zero, cfg, AfterGoal::Leave, &[None], None).unwrap();
    let (method, pairs) = s.floor();
    assert_eq!((method, pairs.len()), ("alternate-windows", 2));
    let (e, z, f) =
        (stats(expert.iter().map(|w| &w.metrics)), stats(zero.iter().map(|w| &w.metrics)), stats(pairs.iter()));
    let m = |st: &std::collections::BTreeMap<String, vibe_trainer::eval::protocol::Stat>, k: &str| st[k].mean.unwrap();
    for k in ["jsd_speed", "jsd_occupancy", "jsd_joint", "jsd_accel", "jsd_yaw_rate", "jsd_nearest", "jsd_ttc"] {
        // replaying the data is the data: no worse than two halves of the data
        assert!(m(&e, k) <= m(&f, k) + 1e-9, "{k}: expert {} floor {}", m(&e, k), m(&f, k));
        // (not exactly 0: simulated velocities are displacements over dt, recorded ones are not)
        assert!(m(&e, k) < 0.01, "{k}: expert {}", m(&e, k));
    }
    for k in vibe_trainer::eval::metrics::metric_infos() {
        let g = |st: &std::collections::BTreeMap<String, vibe_trainer::eval::protocol::Stat>| st[k.key].mean;
        println!("{:>18}: expert {:?} zero {:?} floor {:?}", k.key, g(&e), g(&z), g(&f));
    }
    assert!(m(&e, "realism") > 0.99);
    assert_eq!(m(&e, "collision_rate"), 0.0);
    assert_eq!(m(&e, "offroad_rate"), 0.0);
    assert_eq!(m(&e, "goal_failure_rate"), 0.0);
    assert!(e["goal_failure_rate"].n > 0);
    // standing still: every speed 0 — far from the data's speeds, and far above the floor
    assert!(m(&z, "jsd_speed") > 0.5, "zero policy JSD speed {}", m(&z, "jsd_speed"));
    assert!(m(&z, "jsd_speed") > 5.0 * m(&f, "jsd_speed"));
    assert!(m(&z, "jsd_joint") > m(&f, "jsd_joint"));
    assert!(m(&z, "realism") < m(&e, "realism"));
    assert!(m(&z, "goal_failure_rate") > 0.9, "{}", m(&z, "goal_failure_rate"));
    assert!(expert.iter().all(|w| w.controlled_cars > 0));
    // the rollouts are in the data's format, with the window and the policy recorded
    let name = expert[1].rollout_csv.as_ref().unwrap();
    let t = vibe_shared::formats::trajectory::read_trajectories(&dir.path().join(name)).unwrap();
    assert_eq!(t.extra_columns, ["controlled", "window_start", "policy"]);
    let start = s.windows[1].start_frame;
    assert!(t.rows.iter().all(|r| r.extra[1] == start.to_string() && r.extra[2] == "expert"));
    assert!(t.rows.iter().all(|r| (start..start + 300).contains(&r.point.frame_id)));
    assert!(t.rows.iter().any(|r| r.extra[0] == "1"));
}

#[test]
fn a_short_recording_is_one_window_and_the_floor_its_two_halves() {
    let s = split(4000, 30.0);
    assert_eq!(s.windows.len(), 1);
    assert_eq!(s.windows[0].steps, s.rec.frames());
    let (method, pairs) = s.floor();
    assert_eq!((method, pairs.len()), ("window-halves", 1));
    assert!(pairs[0]["jsd_speed"].unwrap() > 0.0);
    // seeds are ignored by drivers without noise, and results are deterministic
    let cfg = SimConfig { end_on_collision: false, ..Default::default() };
    let a = s.evaluate(&s.scene, &DriverSpec::Zero, cfg, AfterGoal::Leave, &[Some(1), Some(2)], None).unwrap();
    let b = s.evaluate(&s.scene, &DriverSpec::Zero, cfg, AfterGoal::Leave, &[Some(1), Some(2)], None).unwrap();
    assert_eq!(a.len(), 2);
    assert_eq!(a, b);
}

#[test]
fn a_vehicle_that_reaches_its_goal_early_leaves_and_is_scored_by_its_recorded_end() {
    // the straight-line baseline reaches its goal before its recording ends, then stops there
    let s = split(300, 60.0);
    let cfg = SimConfig::default();
    let w = s.windows[0];
    let run = |after: AfterGoal, linear: bool| {
        if linear {
            roll(&s.scene, &s.rec, cfg, after, w.start_frame, w.steps, &mut LinearDriver).unwrap()
        } else {
            roll(&s.scene, &s.rec, cfg, after, w.start_frame, w.steps, &mut ExpertDriver).unwrap()
        }
    };
    let (leave, stay) = (run(AfterGoal::Leave, true), run(AfterGoal::Stay, true));
    // the same vehicles are driven and the same ones finish inside the window: the denominator
    // of the goal-failure rate does not depend on when a vehicle arrives
    assert_eq!((leave.driven, leave.finished), (stay.driven, stay.finished));
    assert!(leave.finished > 0);
    assert!(leave.failed <= stay.failed);
    // vehicles left at their goal: fewer rows, and each driven track that vanished before its
    // recorded end did so within reach of its goal
    assert!(leave.points.len() < stay.points.len(), "{} vs {}", leave.points.len(), stay.points.len());
    let mut last: std::collections::BTreeMap<u32, &vibe_shared::TrajectoryPoint> = Default::default();
    for (p, &c) in leave.points.iter().zip(&leave.controlled) {
        if c {
            last.insert(p.track_id, p);
        }
    }
    let mut early = 0;
    for (id, p) in last {
        let t = &s.rec.tracks[s.rec.track_index(id).unwrap()];
        if p.frame_id < t.last_frame().min(w.start_frame + w.steps as u32 - 1) {
            early += 1;
            let end = t.states.last().unwrap().position();
            let (goal, reach) = s.scene.goal_and_reach(end, &cfg);
            assert!(
                s.scene.within_reach(goal, vibe_shared::GroundPoint::new(p.x, p.y), reach),
                "track {id} left at {p:?}"
            );
        }
    }
    assert!(early > 0, "no vehicle arrived early");
    // the replay is the data: never released early
    let (e_leave, e_stay) = (run(AfterGoal::Leave, false), run(AfterGoal::Stay, false));
    assert_eq!(e_leave.points, e_stay.points);
}
