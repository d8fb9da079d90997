//! The policy runtime (`vibe-policy`, what a simulator embeds) drives a recorded window exactly
//! as the trainer's evaluation does: the same window and exported policy through the trainer's
//! `simulate` (its `Env`, with the ONNX network for actions) and through
//! `vibe_policy::window::drive` (the runtime's `OpenWorld`) give the same rows, the same
//! controlled flags and positions within 1e-4 m at every step (not to the bit: ONNX Runtime's
//! kernels round a row differently in batches of another size).
//!
//! The trainer's own rollout runs the network in libtorch; the two engines agree to 1e-5 on one
//! observation (`policy_export.rs`), and a closed loop can amplify that difference (a LiDAR beam
//! or a path sample switching, a heading held below 0.05 m; a trained BC policy on the demo's
//! data drifts metres within seconds). So against libtorch the test checks each step on its own:
//! the runtime, put at the libtorch rollout's state before every step, lands within 1e-4 m of
//! that rollout's next state; and it prints how far the two closed loops drift apart.

use std::collections::BTreeMap;
use std::sync::Arc;
use tch::{Device, Tensor};
use vibe_trainer::eval::protocol::{simulate, AfterGoal, Driver, DriverSpec};
use vibe_trainer::learn::export::{write, Provenance};
use vibe_trainer::learn::net::{matrix, seeded, NetConfig, Policy, Shape};
use vibe_trainer::sim::lidar::LidarConfig;
use vibe_trainer::sim::obs::SimRules;
use vibe_trainer::sim::record::Recording;
use vibe_trainer::sim::routes::Routes;
use vibe_trainer::sim::world::{Control, Env, SceneIndex, SimConfig, StepInfo, DEFAULT_OFFROAD_TOLERANCE_M};
use vibe_trainer::synth::builtin;
use vibe_trainer::synth::expert::{simulate as traffic, ExpertConfig};

/// The ONNX network of the runtime as a trainer driver.
struct OrtDriver {
    net: vibe_policy::Network,
    routes: Arc<Routes>,
    obs: Vec<f32>,
}

impl Driver for OrtDriver {
    fn label(&self) -> String {
        "ort".into()
    }
    fn routes(&self) -> Option<Arc<Routes>> {
        Some(self.routes.clone())
    }
    fn act(&mut self, env: &Env, slots: &[usize], out: &mut [[f64; 2]]) -> anyhow::Result<()> {
        let len = env.layout().len();
        self.obs.resize(len * slots.len(), 0.0);
        for (i, &k) in slots.iter().enumerate() {
            env.observe(k, &mut self.obs[i * len..(i + 1) * len]);
        }
        let acts = self.net.act(&self.obs, slots.len())?;
        for (o, a) in out.iter_mut().zip(acts.chunks_exact(2)) {
            *o = [f64::from(a[0]), f64::from(a[1])];
        }
        Ok(())
    }
}

type Rows = BTreeMap<(u32, u32), (f64, f64, bool)>;

fn rows(points: &[vibe_shared::TrajectoryPoint], controlled: &[bool]) -> Rows {
    points.iter().zip(controlled).map(|(p, &c)| ((p.track_id, p.frame_id), (p.x, p.y, c))).collect()
}

/// The largest position difference per step from the start, over the rows both have.
fn drift(a: &Rows, b: &Rows, start: u32) -> BTreeMap<u32, f64> {
    let mut by_step = BTreeMap::new();
    for (k, (x, y, _)) in a {
        if let Some((u, v, _)) = b.get(k) {
            let d = (x - u).abs().max((y - v).abs());
            let e = by_step.entry(k.1 - start).or_insert(0.0f64);
            *e = e.max(d);
        }
    }
    by_step
}

#[test]
fn the_runtime_drives_a_window_as_the_trainers_evaluation_does() {
    // a scene, 90 s of traffic, and a window of 40 s from it
    let points = traffic(ExpertConfig { seed: 11, duration_s: 90.0, ..ExpertConfig::default() }).unwrap();
    let scene = Arc::new(SceneIndex::new(builtin::scene(), LidarConfig::default()).unwrap());
    let all =
        Recording::with_checks(&points, Default::default(), Some((&scene.grid, scene.offroad_tolerance_m))).unwrap();
    let from = all.first_frame + 450;
    let window: Vec<_> = points.iter().filter(|p| (from..from + 600).contains(&p.frame_id)).copied().collect();
    let rec = Arc::new(Recording::with_checks(&window, Default::default(), Some((&scene.grid, 1.0))).unwrap());
    let cfg = SimConfig::default();
    let routes = Arc::new(Routes::learn(&scene, &all, cfg.exit_match_m));

    // a policy that drives on at about 7 m/s and steers by its (random) weights, its normaliser
    // fitted to real observations of this scene
    let mut env = Env::new(scene.clone(), Arc::new(all.clone()), cfg, 64);
    env.set_routes(routes.clone());
    env.reset(all.first_frame + 200, &Control::Vehicles).unwrap();
    let layout = env.layout().clone();
    let len = layout.len();
    let mut seen = Vec::new();
    let mut info = vec![StepInfo::default(); 64];
    for _ in 0..150 {
        for k in 0..64 {
            if env.slot_track(k).is_some() {
                let mut o = vec![0.0f32; len];
                env.observe(k, &mut o);
                seen.extend(o);
            }
        }
        let acts: Vec<[f64; 2]> = (0..64).map(|k| env.expert_action(k).unwrap_or([0.0; 2])).collect();
        env.step(&acts, &mut info).unwrap();
    }
    let shape = Shape::of(&layout);
    let mut policy = seeded(5, || Policy::new(shape, &NetConfig::default(), Device::Cpu));
    policy.norm.update(&matrix(&seen, len, Device::Cpu));
    tch::no_grad(|| {
        let mut vars = policy.vs.variables();
        vars.get_mut("head.bias").expect("head.bias").copy_(&Tensor::from_slice(&[0.45f32, 0.0]));
        let w = vars.get_mut("head.weight").expect("head.weight");
        let small = &*w * 0.05;
        w.copy_(&small);
    });
    let dir = tempfile::tempdir().unwrap();
    let onnx = dir.path().join("policy.onnx");
    let rules = SimRules {
        exit_match_m: cfg.exit_match_m,
        goal_radius_m: cfg.goal_radius_m,
        offroad_tolerance_m: DEFAULT_OFFROAD_TOLERANCE_M,
    };
    write(&policy, &layout, &routes, rules, &onnx, Provenance { algorithm: "test", seed: 5, epochs: 0 }).unwrap();
    let scene_file = dir.path().join("scene.geojson");
    vibe_shared::formats::scene::write_scene(&scene_file, &builtin::scene()).unwrap();

    // the runtime
    let mut rt = vibe_policy::Runtime::load(&onnx, &scene_file).unwrap();
    let runtime = vibe_policy::window::drive(&mut rt, &rec, true).unwrap();
    // the trainer's evaluation with the same ONNX network
    let sidecar = vibe_policy::Sidecar::of_policy(&onnx).unwrap();
    let net = vibe_policy::Network::load(&onnx, &sidecar, 1).unwrap();
    let mut ort = OrtDriver { net, routes: routes.clone(), obs: Vec::new() };
    let steps = rec.frames();
    let trainer = simulate(&scene, &rec, cfg, AfterGoal::Leave, rec.first_frame, steps, &mut ort).unwrap();

    let (a, b) = (rows(&trainer.points, &trainer.controlled), rows(&runtime.points, &runtime.controlled));
    assert_eq!(trainer.driven, runtime.driven);
    assert!(runtime.driven >= 8, "{} vehicles driven", runtime.driven);
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>(), "the same road users at the same frames");
    let mut driven_rows = 0;
    for (k, (_, _, c)) in &a {
        assert_eq!(*c, b[k].2, "track {} frame {}: controlled", k.0, k.1);
        driven_rows += usize::from(*c);
    }
    assert!(driven_rows > 1000, "{driven_rows} driven rows");
    let same = drift(&a, &b, rec.first_frame);
    let worst = same.values().fold(0.0f64, |m, &v| m.max(v));
    eprintln!("runtime vs the evaluation's loop, both on ONNX Runtime: largest position difference {worst:.1e} m over {driven_rows} driven rows");
    assert!(worst <= 1e-4, "the runtime drifts {worst} m from the evaluation's loop");

    // the trainer's rollout with libtorch: the same at first, then the closed loop amplifies the
    // engines' last-bit differences
    let weights = dir.path().join("policy.ot");
    policy.vs.save(&weights).unwrap();
    let spec =
        DriverSpec::Policy { weights, net: NetConfig::default(), layout, routes: routes.clone(), label: "tch".into() };
    let mut tch_driver = spec.build(None).unwrap();
    let torch = simulate(&scene, &rec, cfg, AfterGoal::Leave, rec.first_frame, steps, tch_driver.as_mut()).unwrap();
    let d = drift(&rows(&torch.points, &torch.controlled), &b, rec.first_frame);
    let at = |s: u32| d.range(..=s).map(|(_, &v)| v).fold(0.0f64, f64::max);
    eprintln!(
        "libtorch rollout vs runtime, largest position difference up to step 1 / 15 / 45 / 150 / {}: {:.1e} / {:.1e} / {:.1e} / {:.1e} / {:.1e} m",
        steps - 1,
        at(1),
        at(15),
        at(45),
        at(150),
        at(steps as u32)
    );
    assert!(at(1) < 1e-4, "the first step already differs by {} m", at(1));

    // the same observation, action and motion: each step of the runtime taken from the libtorch
    // rollout's state lands where that rollout's next state is
    let mut rt = vibe_policy::Runtime::load(&onnx, &scene_file).unwrap();
    let reference = vibe_policy::window::reference(&torch.points);
    let followed = vibe_policy::window::drive_following(&mut rt, &rec, true, Some(&reference)).unwrap();
    let worst = followed.step_error_m.iter().fold(0.0f64, |m, &v| m.max(v));
    eprintln!(
        "one step from the libtorch rollout's states: largest error {worst:.1e} m over {} steps",
        followed.step_error_m.len()
    );
    assert_eq!(followed.step_error_m.len(), steps - 1);
    assert!(worst <= 1e-4, "a step from the same state lands {worst} m from libtorch's");
}
