//! The simulator core against the built-in roundabout's expert traffic: playback is exact, an
//! agent driven by the expert's own actions retraces its recording with no collision, every
//! vehicle under control at once behaves the same, and bad requests name the agent and frame.

use std::collections::BTreeSet;
use std::sync::Arc;
use vibe_trainer::sim::lidar::LidarConfig;
use vibe_trainer::sim::record::Recording;
use vibe_trainer::sim::world::{Control, Env, Goal, SceneIndex, SimConfig, SimError, StepInfo};
use vibe_trainer::synth::builtin;
use vibe_trainer::synth::expert::{simulate, ExpertConfig};

fn setup(seconds: f64) -> (Arc<SceneIndex>, Arc<Recording>) {
    let points = simulate(ExpertConfig { seed: 3, duration_s: seconds, ..ExpertConfig::default() }).unwrap();
    let scene = builtin::scene();
    let index = SceneIndex::new(scene, LidarConfig::default()).unwrap();
    let rec =
        Recording::with_checks(&points, Default::default(), Some((&index.grid, index.offroad_tolerance_m))).unwrap();
    assert!(rec.starts_off_road.is_empty(), "{:?}", rec.starts_off_road);
    (Arc::new(index), Arc::new(rec))
}

#[test]
fn playback_reproduces_the_recording_exactly() {
    let (scene, rec) = setup(120.0);
    let mut env = Env::new(scene, rec.clone(), SimConfig::default(), 4);
    let start = rec.first_frame + 100;
    env.reset(start, &Control::Tracks(vec![])).unwrap();
    let mut info = vec![StepInfo::default(); 4];
    for f in start..rec.last_frame() {
        assert_eq!(env.frame(), f);
        let ids: BTreeSet<usize> = env.agents().map(|a| a.0).collect();
        let want: BTreeSet<usize> = rec.active(f).iter().map(|&i| i as usize).collect();
        assert_eq!(ids, want, "frame {f}");
        for (t, s, slot) in env.agents() {
            assert!(slot.is_none());
            assert_eq!(&s, rec.tracks[t].at(f).unwrap());
        }
        env.step(&[[0.0; 2]; 4], &mut info).unwrap();
    }
}

#[test]
fn expert_actions_retrace_every_vehicle_without_collisions() {
    let (scene, rec) = setup(180.0);
    let slots = 64;
    let cfg = SimConfig { end_on_collision: false, ..SimConfig::default() };
    let mut env = Env::new(scene, rec.clone(), cfg, slots);
    env.reset(rec.first_frame, &Control::Vehicles).unwrap();
    let mut info = vec![StepInfo::default(); slots];
    let mut actions = vec![[0.0; 2]; slots];
    let (mut steps, mut collisions, mut offroad, mut goals, mut timeouts, mut entered) = (0, 0, 0, 0, 0, 0);
    let mut worst: f64 = 0.0;
    while env.frame() < rec.last_frame() {
        for (k, a) in actions.iter_mut().enumerate() {
            *a = env.expert_action(k).unwrap_or([0.0; 2]);
        }
        env.step(&actions, &mut info).unwrap();
        for (k, i) in info.iter().enumerate() {
            if !i.occupied {
                continue;
            }
            if i.entered {
                entered += 1;
                continue;
            }
            steps += 1;
            collisions += i.collided_agent as usize;
            offroad += i.offroad as usize;
            goals += i.goal as usize;
            timeouts += i.timeout as usize;
            if let (Some(t), Some(s)) = (env.slot_track(k), env.slot_state(k)) {
                let r = rec.tracks[t].at(env.frame()).unwrap();
                worst = worst.max((r.x - s.x).hypot(r.y - s.y));
            }
        }
    }
    println!(
        "steps {steps} entered {entered} collisions {collisions} offroad {offroad} goals {goals} timeouts {timeouts} worst {worst:e} overflow {}",
        env.overflow
    );
    assert_eq!(env.overflow, 0);
    assert!(worst < 1e-9, "expert replay drifted {worst} m");
    assert_eq!(collisions, 0);
    assert_eq!(offroad, 0);
}

#[test]
fn bad_requests_name_the_agent_and_frame() {
    let (scene, rec) = setup(60.0);
    let mut env = Env::new(scene, rec.clone(), SimConfig::default(), 2);
    let last = rec.last_frame();
    assert_eq!(
        env.reset(last + 5, &Control::Tracks(vec![])).unwrap_err(),
        SimError::Frame { frame: last + 5, first: rec.first_frame, last }
    );
    let t = &rec.tracks[0];
    let absent = t.last_frame() + 1;
    assert_eq!(
        env.reset(absent, &Control::Tracks(vec![t.id])).unwrap_err().to_string(),
        format!("track {} is not present at frame {absent}", t.id)
    );
    let ids: Vec<u32> = rec.tracks.iter().take(3).map(|t| t.id).collect();
    assert!(matches!(env.reset(t.first_frame, &Control::Tracks(ids)), Err(SimError::Slots { asked: 3, slots: 2, .. })));
    env.reset(t.first_frame, &Control::Tracks(vec![t.id])).unwrap();
    let mut info = [StepInfo::default(); 2];
    let err = env.step(&[[f64::NAN, 0.0], [0.0, 0.0]], &mut info).unwrap_err();
    assert_eq!(err.to_string(), format!("track {} frame {}: action (NaN, 0) is not finite", t.id, t.first_frame));
    // an empty slot's action is ignored, whatever it is
    env.step(&[[0.1, 0.0], [f64::NAN, f64::NAN]], &mut info).unwrap();
}

#[test]
fn observations_follow_the_sidecar_layout() {
    let (scene, rec) = setup(90.0);
    let car = rec.tracks.iter().find(|t| t.class.is_vehicle() && t.states.len() > 200).unwrap();
    let v4 = SimConfig { path_priority: false, ..SimConfig::default() };
    let mut env = Env::new(scene.clone(), rec.clone(), v4, 1);
    env.reset(car.first_frame + 30, &Control::Tracks(vec![car.id])).unwrap();
    let layout = env.layout().clone();
    let sidecar = serde_json::to_value(layout.sidecar()).unwrap();
    assert_eq!(sidecar["observation"]["length"], layout.len());
    assert_eq!(layout.len(), 4 * 4 * 64 + 6 + 4 + 2 * 8 + 1 + 6);
    assert_eq!(sidecar["layout_version"], 4);
    assert!(serde_json::to_value(&layout).unwrap().get("path_priority").is_none(), "version 4 writes as before");
    let prio = Env::new(scene.clone(), rec.clone(), SimConfig::default(), 1);
    let prio_sidecar = serde_json::to_value(prio.layout().sidecar()).unwrap();
    assert_eq!((prio_sidecar["layout_version"].as_u64(), prio.layout().len()), (Some(5), layout.len()));
    assert!(prio_sidecar["observation"]["path_ahead_rule"].as_str().unwrap().contains("priority (layout version 5)"));
    assert_eq!(sidecar["observation"]["path_ahead"]["offset"], layout.len() - 6);
    assert_eq!(layout.path_offset(), Some(layout.len() - 6));
    assert_eq!(sidecar["observation"]["route_waypoints"]["offset"], layout.route_offset());
    let scalars = sidecar["observation"]["scalars"]["offset"].as_u64().unwrap() as usize;
    let hot = sidecar["observation"]["goal_exit_one_hot"]["offset"].as_u64().unwrap() as usize;
    let mut obs = vec![0.0f32; layout.len()];
    env.observe(0, &mut obs);
    let s = env.slot_state(0).unwrap();
    assert!((obs[scalars] as f64 - s.psi.cos()).abs() < 1e-6 && (obs[scalars + 1] as f64 - s.psi.sin()).abs() < 1e-6);
    assert!((obs[scalars + 2] as f64 - s.speed()).abs() < 1e-5);
    // the goal is the exit the car leaves by: exactly one 1 in the one-hot
    let Goal::Exit(e) = env.slot_goal(0).unwrap() else { panic!("a builtin car ends at an exit") };
    let one_hot = &obs[hot..layout.route_offset()];
    // without routes the waypoints lie on the straight line to the goal, d metres away
    let w = &obs[layout.route_offset()..];
    for (i, d) in layout.route_ahead_m.iter().enumerate() {
        assert!(((w[2 * i] as f64).hypot(w[2 * i + 1] as f64) - d).abs() < 1e-4, "waypoint {i}: {w:?}");
    }
    assert_eq!(one_hot.iter().filter(|&&v| v == 1.0).count(), 1);
    assert_eq!(one_hot[e], 1.0);
    // distances are normalised; the stack's newest scan equals a fresh scan of the same moment
    assert!(obs[..layout.lidar_len()].chunks(64).step_by(4).all(|c| c.iter().all(|v| (0.0..=1.0).contains(v))));
    let mut info = [StepInfo::default(); 1];
    let mut before = obs.clone();
    let dist0 = obs[scalars + 3];
    for _ in 0..30 {
        let a = env.expert_action(0).unwrap();
        env.step(&[a], &mut info).unwrap();
        before.copy_from_slice(&obs);
        env.observe(0, &mut obs);
    }
    // the stack shifts: the previous observation's newest three scans are this one's oldest three
    let scan = layout.scan_len();
    assert_eq!(&obs[..3 * scan], &before[scan..4 * scan]);
    assert!(obs[scalars + 3] < dist0, "the expert gets nearer its goal");
}

/// With `pace` the observation ends with the agent's recorded pace from the frame it took
/// control (its path, sampled once a second, over the time to its last frame), constant over
/// the episode; the sidecar says where and gives the recording's median for agents without one.
#[test]
fn the_pace_ends_the_observation_and_stays_constant() {
    let (scene, rec) = setup(90.0);
    let car = rec.tracks.iter().find(|t| t.class.is_vehicle() && t.states.len() > 200).unwrap();
    let plain = Env::new(scene.clone(), rec.clone(), SimConfig { pace: false, path: false, ..SimConfig::default() }, 1);
    assert_eq!(plain.layout().sidecar().layout_version, 2);
    let plain = plain.layout().len();
    let mut env = Env::new(scene, rec.clone(), SimConfig { pace: true, path: false, ..SimConfig::default() }, 1);
    let start = car.first_frame + 30;
    env.reset(start, &Control::Tracks(vec![car.id])).unwrap();
    let layout = env.layout().clone();
    assert_eq!(layout.len(), plain + 1);
    let sidecar = serde_json::to_value(layout.sidecar()).unwrap();
    assert_eq!(sidecar["layout_version"], 3);
    assert_eq!(sidecar["observation"]["pace"]["offset"], layout.len() - 1);
    let default = sidecar["observation"]["pace"]["default_mps"].as_f64().unwrap();
    assert!((1.0..15.0).contains(&default), "median pace {default}");
    // the pace by hand: the recorded path from `start`, a point a second, to the last state
    let rest = &car.states[30..];
    let every = (1.0 / rec.dt).round() as usize;
    let mut pts: Vec<_> = rest.iter().step_by(every).map(|s| (s.x, s.y)).collect();
    if (rest.len() - 1) % every != 0 {
        pts.push((rest[rest.len() - 1].x, rest[rest.len() - 1].y));
    }
    let length: f64 = pts.windows(2).map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1)).sum();
    let want = length / ((rest.len() - 1) as f64 * rec.dt);
    let mut obs = vec![0.0f32; layout.len()];
    env.observe(0, &mut obs);
    assert!((obs[layout.len() - 1] as f64 - want).abs() < 1e-4, "pace {} vs {want}", obs[layout.len() - 1]);
    let mut info = [StepInfo::default(); 1];
    for _ in 0..20 {
        env.step(&[[0.0, 0.0]], &mut info).unwrap();
        env.observe(0, &mut obs);
        assert!((obs[layout.len() - 1] as f64 - want).abs() < 1e-4, "the pace changed while standing still");
    }
    // a track's pace is its speed when under a second of it is left, and 0 outside it
    assert_eq!(car.pace(car.last_frame(), rec.dt), car.states.last().unwrap().speed());
    assert_eq!(car.pace(car.last_frame() + 1, rec.dt), 0.0);
}

#[test]
fn a_vehicle_starting_in_an_obstacle_is_counted_and_simulated_from_there() {
    let scene = builtin::scene();
    let index = SceneIndex::new(scene, LidarConfig::default()).unwrap();
    let mut points = simulate(ExpertConfig { seed: 3, duration_s: 30.0, ..ExpertConfig::default() }).unwrap();
    // move one car's whole track onto the central island (an obstacle, 7 m inside its edge)
    let victim = points.iter().find(|p| p.agent_type.is_vehicle()).unwrap().track_id;
    for p in points.iter_mut().filter(|p| p.track_id == victim) {
        (p.x, p.y) = (1.0, 0.5);
    }
    let rec = Recording::with_checks(&points, Default::default(), Some((&index.grid, index.offroad_tolerance_m)))
        .expect("where a vehicle is, is a fact of the data, not a refusal");
    assert_eq!(rec.starts_off_road, vec![victim]);
    assert!(index.off_road(vibe_shared::GroundPoint::new(1.0, 0.5)));
}

/// The path-ahead block (layout version 4): over an expert replay through traffic, whenever it
/// names a road user on the route ahead, one stands within that gap of the car, and its
/// relative speed is that of a road user present; with nothing near, it says none.
#[test]
fn the_path_ahead_names_a_road_user_that_is_there() {
    let (scene, rec) = setup(90.0);
    let mut env = Env::new(scene, rec.clone(), SimConfig::default(), 1);
    let layout = env.layout().clone();
    let at = layout.path_offset().expect("on by default");
    let range = layout.lidar.range;
    let (mut named, mut none) = (0, 0);
    for car in rec.tracks.iter().filter(|t| t.class.is_vehicle() && t.states.len() > 150).take(6) {
        env.reset(car.first_frame + 5, &Control::Tracks(vec![car.id])).unwrap();
        let mut obs = vec![0.0f32; layout.len()];
        let mut info = [StepInfo::default(); 1];
        for _ in 0..120 {
            env.observe(0, &mut obs);
            let f = &obs[at..at + 6];
            assert!(
                f.iter().enumerate().all(|(i, v)| i == 1 || (0.0..=1.0).contains(v)) && (f[2] == 0.0 || f[2] == 1.0),
                "{f:?}"
            );
            let me = env.slot_state(0).unwrap();
            let frame = env.frame();
            let nearest = (rec.active(frame).iter())
                .map(|&i| &rec.tracks[i as usize])
                .filter(|t| t.id != car.id)
                .filter_map(|t| t.at(frame))
                .map(|s| s.position().distance(me.position()))
                .fold(f64::INFINITY, f64::min);
            if f[0] < 1.0 {
                named += 1;
                // on the route within the gap: its centre within gap + our half length + its
                // half diagonal (a bus's, at most 7 m) + the corridor's half width
                assert!(
                    nearest <= f[0] as f64 * range + 0.5 * car.length + 7.0 + 2.0,
                    "gap {} but nearest {nearest}",
                    f[0]
                );
            } else {
                none += 1;
                assert_eq!(f[1], 0.0);
            }
            if nearest > range + 10.0 {
                assert_eq!(f, [1.0, 0.0, 0.0, 1.0, 1.0, 1.0], "nothing within {nearest} m");
            }
            let Some(a) = env.expert_action(0) else { break };
            env.step(&[a], &mut info).unwrap();
            if info[0].done {
                break;
            }
        }
    }
    assert!(named > 20 && none > 20, "the replay should meet traffic and open road: {named} / {none}");
}
