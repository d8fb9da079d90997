//! Route prototypes and the route waypoints, on the built-in roundabout's expert traffic; and
//! the closed-loop check of issue 23: a BC policy trained on a small budget with a fixed seed
//! drives every vehicle of held-out traffic, and its off-road rate must stay under a bound.

use std::sync::Arc;
use tch::Device;
use vibe_trainer::eval::protocol::{stats, AfterGoal, DriverSpec, Split};
use vibe_trainer::learn::check::closed_loop;
use vibe_trainer::learn::config::{Algorithm, TrainConfig};
use vibe_trainer::learn::env::expert_pairs;
use vibe_trainer::learn::ppo::mean_actions;
use vibe_trainer::learn::train::{train, TrainRequest};
use vibe_trainer::sim::obs::ROUTE_AHEAD_M;
use vibe_trainer::sim::record::Recording;
use vibe_trainer::sim::routes::Routes;
use vibe_trainer::sim::world::{Control, Env, SceneIndex, SimConfig, StepInfo};
use vibe_trainer::synth::expert::{simulate, ExpertConfig};

fn scene() -> Arc<SceneIndex> {
    Arc::new(SceneIndex::new(vibe_trainer::synth::builtin::scene(), Default::default()).unwrap())
}

fn traffic(scene: &SceneIndex, seed: u64, seconds: f64) -> Arc<Recording> {
    let pts = simulate(ExpertConfig { seed, duration_s: seconds, ..Default::default() }).unwrap();
    Arc::new(Recording::with_checks(&pts, Default::default(), Some((&scene.grid, scene.offroad_tolerance_m))).unwrap())
}

#[test]
fn routes_are_on_the_road_and_lead_held_out_vehicles_to_their_exits() {
    let scene = scene();
    let cfg = SimConfig::default();
    let routes = Arc::new(Routes::learn(&scene, &traffic(&scene, 2, 240.0), cfg.exit_match_m));
    println!("{} routes", routes.len());
    for r in routes.routes() {
        println!("  {:?} -> {:?}: {} tracks, {} m", r.entry, r.exit, r.tracks, r.points.len());
    }
    // four arms: a route from each entry to each other exit (no U-turns in the expert's traffic)
    assert!(routes.len() >= 12, "{} routes", routes.len());
    for (k, r) in routes.routes().iter().enumerate() {
        let off = r.points.iter().filter(|p| scene.off_road(vibe_shared::GroundPoint::new(p[0], p[1]))).count();
        assert_eq!(off, 0, "route {k} has {off} of {} points off the road", r.points.len());
    }
    // held-out traffic: every vehicle that enters at an arm finds a route to its exit, and its
    // recorded path stays near that route (the picked route is the one it drives)
    let held_out = traffic(&scene, 9, 120.0);
    let mut env = Env::new(scene.clone(), held_out.clone(), cfg, 1);
    env.set_routes(routes.clone());
    let (mut picked, mut near, mut total) = (0, 0usize, 0usize);
    let mut obs = vec![0.0f32; env.layout().len()];
    let mut info = [StepInfo::default()];
    let tracks: Vec<_> = held_out.tracks.iter().filter(|t| t.class.is_vehicle() && t.states.len() > 30).collect();
    for t in &tracks {
        env.reset(t.first_frame, &Control::Tracks(vec![t.id])).unwrap();
        let Some(_) = env.slot_route(0) else { continue };
        picked += 1;
        // replay the recording; the 1 m waypoint stays beside the vehicle (its lane)
        while env.slot_track(0).is_some() {
            env.observe(0, &mut obs);
            let w = &obs[env.layout().route_offset()..];
            total += 1;
            near += (w[1].abs() < 2.0 && w[0] > -1.0 && w[0] < 3.0) as usize;
            env.step_replay(&mut info);
        }
    }
    println!(
        "{picked} of {} held-out vehicle tracks have a route; waypoint near on {near} of {total} steps",
        tracks.len()
    );
    assert_eq!(picked, tracks.len(), "every held-out vehicle has a route to its exit");
    assert!(
        near as f64 >= 0.95 * total as f64,
        "the route's first waypoint is beside the vehicle on {near} of {total} steps"
    );
    assert_eq!(env.layout().route_len(), 2 * ROUTE_AHEAD_M.len());
}

#[test]
fn routes_survive_their_file_and_bad_files_are_named() {
    let scene = scene();
    let routes = Routes::learn(&scene, &traffic(&scene, 2, 60.0), 8.0);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("routes.json");
    routes.write(&p).unwrap();
    assert_eq!(Routes::read(&p).unwrap(), routes);
    std::fs::write(&p, "{\"version\": 1, \"match_m\": 8.0, \"routes\": [{\"entry\": null, \"exit\": 1, \"tracks\": 1, \"points\": [[0, 0]]}]}").unwrap();
    let e = Routes::read(&p).unwrap_err().to_string();
    assert!(e.contains("routes.json") && e.contains("route 0"), "{e}");
    std::fs::write(&p, "not json").unwrap();
    assert!(Routes::read(&p).unwrap_err().to_string().contains("routes.json"));
}

/// The bound of the closed-loop check: at most this fraction of the held-out vehicles a BC
/// policy drives may go off the road (issue 23's target for the demo's exported policy).
const MAX_OFFROAD: f64 = 0.10;

#[test]
fn a_bc_policy_stays_on_the_road_in_closed_loop_on_held_out_traffic() {
    let scene = scene();
    let train_rec = traffic(&scene, 2, 240.0);
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = TrainConfig::default();
    cfg.run.epochs = 300;
    cfg.run.checkpoint_every = 300;
    cfg.run.max_expert_pairs = 20_000;
    let req = TrainRequest {
        algorithm: Algorithm::Bc,
        seed: 1,
        scene: scene.clone(),
        train: train_rec,
        out: dir.path().to_path_buf(),
        resume: false,
        device: Device::Cpu,
        stop_after: None,
        progress: false,
        init_from: None,
    };
    let done = train(&cfg, &req).unwrap();
    let layout: vibe_trainer::sim::obs::ObsLayout =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("layout.json")).unwrap()).unwrap();
    let spec = DriverSpec::Policy {
        weights: dir.path().join("policy.ot"),
        net: cfg.net,
        layout,
        routes: done.routes.clone(),
        label: "bc".into(),
    };
    // diagnosis 1: the evaluation path sees the observation the training path saw and acts as
    // the training path's forward pass does, bit for bit (one held-out track, expert actions)
    let held_out = traffic(&scene, 7, 120.0);
    let train_cfg = cfg.sim.sim_config();
    let (pairs_obs, pairs_act) = expert_pairs(&scene, &held_out, &done.routes, train_cfg, 1).unwrap();
    let mut driver = spec.build(None).unwrap();
    let mut env = Env::new(scene.clone(), held_out.clone(), train_cfg, 1);
    env.set_routes(done.routes.clone());
    let len = env.layout().len();
    let (mut row, mut info, mut out) = (vec![0.0f32; len], [StepInfo::default()], [[0.0f64; 2]]);
    let (mut n, mut err_eval, mut err_train) = (0usize, 0.0, 0.0);
    let mut want_train = mean_actions(&done.policy, &pairs_obs, len);
    // the evaluation drives the network's action through the layout's shield; so does training's
    // rollout, from the same observation
    if let Some(shield) = vibe_trainer::sim::shield::Shield::of(env.layout()) {
        shield.apply_rows(&pairs_obs, len, &mut want_train);
    }
    for t in held_out.tracks.iter().filter(|t| t.class.is_vehicle() && t.states.len() >= 2) {
        env.reset(t.first_frame, &Control::Tracks(vec![t.id])).unwrap();
        while let Some(a) = env.expert_action(0) {
            env.observe(0, &mut row);
            assert_eq!(row[..], pairs_obs[n * len..(n + 1) * len], "observation {n} differs between the paths");
            driver.act(&env, &[0], &mut out).unwrap();
            // one row against the training path's whole batch: float32 rounding of the matrix
            // products only (batch size changes the kernels' summation order)
            let d = (out[0][0] - want_train[n][0]).abs().max((out[0][1] - want_train[n][1]).abs());
            assert!(d < 1e-5, "action {n} differs between the paths by {d} m: {:?} {:?}", out[0], want_train[n]);
            assert_eq!(a, pairs_act[n]);
            err_eval += (out[0][0] - a[0]).powi(2) + (out[0][1] - a[1]).powi(2);
            err_train += (want_train[n][0] - a[0]).powi(2) + (want_train[n][1] - a[1]).powi(2);
            n += 1;
            env.step(&[a], &mut info).unwrap();
            if info[0].done {
                break;
            }
        }
    }
    assert_eq!(n, pairs_act.len());
    println!(
        "open loop on held-out pairs: mse {:.5} m² (eval path) = {:.5} m² (training path), {n} pairs",
        err_eval / n as f64,
        err_train / n as f64
    );

    // held-out traffic of another seed, one window of every vehicle under the policy
    let split = Split::new(scene.clone(), held_out, 4000);
    let sim = SimConfig { end_on_collision: false, ..cfg.sim.sim_config() };
    let bc =
        stats(split.evaluate(&scene, &spec, sim, AfterGoal::Leave, &[None], None).unwrap().iter().map(|w| &w.metrics));
    let cv = stats(
        split
            .evaluate(&scene, &DriverSpec::ConstantVelocity, sim, AfterGoal::Leave, &[None], None)
            .unwrap()
            .iter()
            .map(|w| &w.metrics),
    );
    let m = |st: &std::collections::BTreeMap<String, vibe_trainer::eval::protocol::Stat>, k: &str| st[k].mean.unwrap();
    // diagnosis 2: one vehicle at a time under the policy, the others replayed
    let alone = closed_loop(&done.policy, &scene, &split.rec, &done.routes, train_cfg, 1000).unwrap();
    println!(
        "one at a time: {} of {} tracks reached the goal, {} collided or left the road; after 1/5/20 s: {:?}",
        alone.goals, alone.tracks, alone.collisions, alone.at
    );
    for k in ["offroad_rate", "collision_rate", "goal_failure_rate", "jsd_speed", "jsd_occupancy", "jsd_joint"] {
        println!("{k:>18}: bc {:.3} cv {:.3}", m(&bc, k), m(&cv, k));
    }
    assert!(
        m(&bc, "offroad_rate") <= MAX_OFFROAD,
        "BC drove {:.1} % of the vehicles off the road",
        100.0 * m(&bc, "offroad_rate")
    );
    assert!(m(&bc, "jsd_joint") < m(&cv, "jsd_joint"), "BC is no better than constant velocity");
}
