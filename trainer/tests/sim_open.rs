//! The open world (the simulator core driven from outside, as the policy runtime drives it) sees
//! exactly what the recording world sees: the same window driven through `Env` and through
//! `OpenWorld`, fed the recording's other road users frame by frame, gives bit-identical
//! observations and states for every agent at every step, with the same goals reached.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;
use vibe_trainer::sim::lidar::LidarConfig;
use vibe_trainer::sim::record::Recording;
use vibe_trainer::sim::routes::Routes;
use vibe_trainer::sim::world::open::{AgentSpec, GoalSpec, OpenError, OpenWorld, RoadUser};
use vibe_trainer::sim::world::{Control, Env, Goal, SceneIndex, SimConfig, StepInfo};
use vibe_trainer::synth::builtin;
use vibe_trainer::synth::expert::{simulate, ExpertConfig};

fn setup(seconds: f64) -> (Arc<SceneIndex>, Arc<Recording>) {
    let points = simulate(ExpertConfig { seed: 5, duration_s: seconds, ..ExpertConfig::default() }).unwrap();
    let index = SceneIndex::new(builtin::scene(), LidarConfig::default()).unwrap();
    let rec =
        Recording::with_checks(&points, Default::default(), Some((&index.grid, index.offroad_tolerance_m))).unwrap();
    (Arc::new(index), Arc::new(rec))
}

/// A deterministic stand-in for a policy: drive on at the observed speed, steer towards the
/// second route waypoint, brake when the path ahead is short. Any function of the observation
/// will do; this one keeps the cars on the road long enough to meet each other.
fn controller(obs: &[f32], env: &Env) -> [f64; 2] {
    let l = env.layout();
    let tail = l.lidar_len();
    let speed = f64::from(obs[tail + 2]);
    let r = l.route_offset();
    let (wx, wy) = (f64::from(obs[r + 2]), f64::from(obs[r + 3]));
    let gap = l.path_offset().map_or(1.0, |i| f64::from(obs[i]));
    let v = (speed + if gap < 0.3 { -1.5 } else { 0.5 }).clamp(0.0, 12.0) * l.dt;
    let turn = wy.atan2(wx.max(0.1)).clamp(-0.6, 0.6);
    [v * turn.cos(), v * turn.sin()]
}

fn user(rec: &Recording, t: usize, f: u32) -> RoadUser {
    let tr = &rec.tracks[t];
    RoadUser { id: u64::from(tr.id), class: tr.class, length: tr.length, width: tr.width, state: *tr.at(f).unwrap() }
}

#[test]
fn a_window_driven_from_outside_matches_the_recording_world_bit_for_bit() {
    let (scene, rec) = setup(150.0);
    let routes = Arc::new(Routes::learn(&scene, &rec, SimConfig::default().exit_match_m));
    let slots = 64;
    let cfg = SimConfig { end_on_collision: false, ..SimConfig::default() };
    let start = rec.first_frame + 300;
    let steps = 450; // 30 s at 15 Hz
    let mut env = Env::new(Arc::clone(&scene), Arc::clone(&rec), cfg, slots);
    env.set_routes(Arc::clone(&routes));
    env.reset(start, &Control::Vehicles).unwrap();
    let mut world = OpenWorld::new(Arc::clone(&scene), Arc::clone(&routes), env.layout().clone(), cfg.goal_radius_m);
    let len = env.layout().len();

    // the frames before the window: everyone as recorded, nobody controlled
    for f in start - (cfg.stack as u32 - 1)..start {
        let others: Vec<RoadUser> = rec.active(f).iter().map(|&t| user(&rec, t as usize, f)).collect();
        assert!(world.frame(&others, &[]).unwrap().is_empty());
    }
    let spec = |t: usize, f: u32, env: &Env| -> AgentSpec {
        let slot = (0..env.slots()).find(|&k| env.slot_track(k) == Some(t)).expect("controlled in the env");
        let (goal, reach) = env.slot_goal_reach(slot).unwrap();
        let goal = match goal {
            Goal::Exit(k) => GoalSpec::Exit(env.scene().exit_id(k)),
            Goal::Point(p) => GoalSpec::Point(p),
        };
        AgentSpec { user: user(&rec, t, f), goal, reach_m: Some(reach), pace: env.slot_pace(slot) }
    };
    let id_of = |t: usize| u64::from(rec.tracks[t].id);
    // tracks the env controlled and released (at their goal or the end of their recording)
    let mut left: BTreeSet<usize> = BTreeSet::new();
    let mut env_goals: BTreeSet<u64> = BTreeSet::new();
    let mut info = vec![StepInfo::default(); slots];
    let mut actions = vec![[0.0; 2]; slots];
    let (mut compared, mut entered_later, mut goals, mut met) = (0usize, 0usize, 0usize, 0usize);
    for step in 0..=steps {
        let f = env.frame();
        // the agents the env took this frame enter the open world; the rest are others
        let now: BTreeSet<usize> = (0..slots).filter_map(|k| env.slot_track(k)).collect();
        let in_world: BTreeSet<u64> = world.agents().map(|(id, _)| id).collect();
        let entering: Vec<AgentSpec> =
            now.iter().filter(|&&t| !in_world.contains(&id_of(t))).map(|&t| spec(t, f, &env)).collect();
        if step > 0 {
            entered_later += entering.len();
        }
        let others: Vec<RoadUser> = rec
            .active(f)
            .iter()
            .map(|&t| t as usize)
            .filter(|t| !now.contains(t) && !left.contains(t))
            .map(|t| user(&rec, t, f))
            .collect();
        let sensed = world.frame(&others, &entering).unwrap();
        let ours: BTreeSet<u64> = sensed.iter().filter(|(_, s)| s.goal).map(|(id, _)| *id).collect();
        assert_eq!(ours, std::mem::take(&mut env_goals), "frame {f}: the agents at their goal");
        met += sensed.iter().filter(|(_, s)| s.collided).count();
        for &id in &ours {
            world.remove(id).unwrap();
            goals += 1;
        }
        // observations and states, agent by agent
        let mut obs = vec![0.0f32; world.len() * len];
        world.observe(&mut obs).unwrap();
        let by_id: BTreeMap<u64, &[f32]> = world.agents().map(|(id, _)| id).zip(obs.chunks(len)).collect();
        let states: BTreeMap<u64, _> = world.agents().collect();
        let mut theirs = vec![0.0f32; len];
        for (k, action) in actions.iter_mut().enumerate() {
            let Some(t) = env.slot_track(k) else { continue };
            let id = id_of(t);
            env.observe(k, &mut theirs);
            let o = by_id.get(&id).unwrap_or_else(|| panic!("frame {f}: agent {id} is not in the open world"));
            assert!(*o == &theirs[..], "frame {f}: agent {id}'s observation differs");
            assert_eq!(states[&id], env.slot_state(k).unwrap(), "frame {f}: agent {id}'s state");
            *action = controller(&theirs, &env);
            compared += 1;
        }
        if step == steps {
            break;
        }
        let slot_of: BTreeMap<u64, usize> =
            (0..slots).filter_map(|k| env.slot_track(k).map(|t| (id_of(t), k))).collect();
        // an agent leaving at its goal moves too (it is gone in the next frame)
        let ours_actions: Vec<[f64; 2]> =
            world.agents().map(|(id, _)| slot_of.get(&id).map_or([0.0; 2], |&k| actions[k])).collect();
        world.act(&ours_actions).unwrap();
        let before: Vec<Option<usize>> = (0..slots).map(|k| env.slot_track(k)).collect();
        env.step(&actions, &mut info).unwrap();
        for k in 0..slots {
            let (Some(t), i) = (before[k], info[k]) else { continue };
            if i.timeout {
                world.remove(id_of(t)).unwrap();
                left.insert(t);
            } else if i.goal {
                env_goals.insert(id_of(t));
                if i.done {
                    left.insert(t);
                }
            }
        }
    }
    assert!(compared > 2000, "{compared} agent-steps compared");
    assert!(entered_later > 5 && goals > 5, "{entered_later} agents entered later, {goals} reached their goal");
    eprintln!("compared {compared} agent-steps, {entered_later} entered later, {goals} goals, {met} collisions");

    // bad input is refused with the agent named, and changes nothing
    let n = world.len();
    let bad = RoadUser {
        id: 7_000_001,
        class: vibe_shared::RoadUserClass::Car,
        length: f64::NAN,
        width: 1.8,
        state: world.agents().next().unwrap().1,
    };
    let e = world.frame(&[bad], &[]).unwrap_err();
    assert!(matches!(e, OpenError::Bad { id: 7_000_001, field: "length", .. }), "{e}");
    let twice = RoadUser { length: 4.5, ..bad };
    assert_eq!(world.frame(&[twice, twice], &[]).unwrap_err(), OpenError::DuplicateId(7_000_001));
    let lost = AgentSpec { user: twice, goal: GoalSpec::Exit(999), reach_m: None, pace: Some(5.0) };
    assert!(matches!(world.frame(&[], &[lost]).unwrap_err(), OpenError::UnknownExit { exit: 999, .. }));
    assert_eq!(world.act(&[[0.0; 2]; 1]).unwrap_err(), OpenError::Actions { got: 1, agents: n });
    assert_eq!(world.len(), n);
}
