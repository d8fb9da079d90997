//! The trainer is not tied to the built-in scene: a Lanelet2 map (the format of INTERACTION,
//! inD, rounD) and INTERACTION-format trajectory CSV at 10 Hz go through prepare → train → eval
//! with no code change, and its exported policy drives the test split in the policy runtime and
//! inside SUMO (the network built from the routes learnt on this map).
//!
//! The map is the small INTERACTION-layout fixture of `shared/tests/fixtures` (a straight
//! two-lane road, 80 m, eastbound lane y ∈ [1000, 1003.5], westbound [1003.5, 1007], two
//! crosswalks, exits at both ends). The traffic is written here in INTERACTION's own CSV layout:
//! cars arriving at both ends every 5–8 s, each with its own speed (9–11 m/s) and a gentle speed
//! change, at 10 Hz (a first version let fast cars run into slow ones; prepare dropped them as
//! collisions, as it should).

use std::path::Path;
use tch::Device;
use vibe_shared::formats::lanelet2::{read_lanelet2, ImportOptions};
use vibe_shared::formats::scene::write_scene;
use vibe_shared::formats::trajectory::{write_trajectories, TrajectoryTable};
use vibe_shared::{RoadUserClass, TrajectoryPoint};
use vibe_trainer::eval::protocol::AfterGoal;
use vibe_trainer::eval::run::{evaluate, EvalRequest, Select};
use vibe_trainer::learn::config::{Algorithm, TrainConfig};
use vibe_trainer::learn::train::{train, TrainRequest};
use vibe_trainer::prepare::{run as prepare, PrepareConfig};
use vibe_trainer::sim::lidar::LidarConfig;
use vibe_trainer::sim::record::Recording;
use vibe_trainer::sim::world::SceneIndex;

/// Cars on both lanes for `seconds` at 10 Hz (deterministic).
fn traffic(seconds: f64) -> Vec<TrajectoryPoint> {
    let mut out = Vec::new();
    let mut id = 1;
    let frames = (seconds * 10.0) as u32;
    for lane in 0..2 {
        let (y, dir, x0): (f64, f64, f64) = if lane == 0 { (1001.75, 1.0, 1000.5) } else { (1005.25, -1.0, 1079.5) };
        let mut start = 3 * lane as u32;
        while start + 20 < frames {
            let v0 = 9.0 + ((id * 37) % 20) as f64 / 10.0; // 9–11 m/s: no car catches the one ahead
            let dv = if id % 2 == 0 { 0.2 } else { -0.2 }; // m/s², gentle
            let (mut x, mut v) = (x0, v0);
            let mut f = start;
            while f < frames && (x - x0).abs() < 79.0 {
                out.push(TrajectoryPoint {
                    track_id: id,
                    frame_id: f + 1,
                    timestamp_ms: (f as i64 + 1) * 100,
                    agent_type: RoadUserClass::Car,
                    x,
                    y,
                    vx: dir * v,
                    vy: 0.0,
                    psi_rad: if dir > 0.0 { 0.0 } else { std::f64::consts::PI },
                    length: 4.5,
                    width: 1.8,
                });
                v = (v + dv * 0.1).clamp(8.0, 12.0);
                x += dir * v * 0.1;
                f += 1;
            }
            id += 1;
            start += 50 + (id * 13) % 30; // 5–8 s apart
        }
    }
    out
}

#[test]
fn a_lanelet2_map_and_interaction_csv_go_through_prepare_train_and_eval() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/tests/fixtures/lanelet2_small.osm");
    let dir = tempfile::tempdir().unwrap();
    let imported = read_lanelet2(&fixture, &ImportOptions::default()).expect("the fixture imports");
    assert_eq!(imported.scene.exits.len(), 2);
    let scene_path = dir.path().join("scene.geojson");
    write_scene(&scene_path, &imported.scene).unwrap();
    let csv = dir.path().join("vehicle_tracks_000.csv");
    write_trajectories(&csv, &TrajectoryTable::from_points(traffic(240.0))).unwrap();

    // prepare: nothing implausible in this traffic, so nothing may be dropped
    let prep = dir.path().join("prepared");
    let summary = prepare(&[csv], Some(&scene_path), &prep, &PrepareConfig::default()).expect("prepare");
    let json = serde_json::to_value(&summary).unwrap();
    println!("prepare: {}", serde_json::to_string(&json["dropped"]).unwrap_or_default());
    assert!(json["dropped"].as_array().is_none_or(|d| d.is_empty()), "prepare dropped tracks: {}", json["dropped"]);

    // train: the recording is at 10 Hz, and the simulator takes its step from the data
    let scene = std::sync::Arc::new(SceneIndex::new(imported.scene.clone(), LidarConfig::default()).unwrap());
    let table = vibe_shared::formats::trajectory::read_trajectories(&prep.join("train.csv")).unwrap();
    let points: Vec<_> = table.points().copied().collect();
    let rec = std::sync::Arc::new(
        Recording::with_checks(&points, Default::default(), Some((&scene.grid, scene.offroad_tolerance_m))).unwrap(),
    );
    assert!((rec.dt - 0.1).abs() < 1e-9, "dt {}", rec.dt);
    let mut cfg = TrainConfig::default();
    cfg.run.epochs = 2;
    cfg.run.checkpoint_every = 1;
    cfg.run.interactions_per_epoch = 128;
    cfg.run.envs = 4;
    cfg.run.max_expert_pairs = 1000;
    let mut runs = Vec::new();
    for alg in [Algorithm::Bc, Algorithm::HorizonGail] {
        let out = dir.path().join(alg.name());
        let req = TrainRequest {
            algorithm: alg,
            seed: 1,
            scene: scene.clone(),
            train: rec.clone(),
            out: out.clone(),
            resume: false,
            device: Device::Cpu,
            stop_after: None,
            progress: false,
            init_from: None,
        };
        let done = train(&cfg, &req).expect("train");
        assert_eq!(done.epochs, 2);
        let side: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("policy.json")).unwrap()).unwrap();
        assert_eq!(side["dt_s"], 0.1);
        assert_eq!(side["observation"]["goal_exit_one_hot"]["exit_ids"], serde_json::json!([1, 2]));
        runs.push(out.display().to_string());
    }
    runs.push("builtin:expert".into());

    // eval on the held-out split, with model selection on the validation split
    let report = evaluate(&EvalRequest {
        scene: scene_path.clone(),
        test: prep.join("test.csv"),
        val: Some(prep.join("validation.csv")),
        runs,
        seeds: vec![],
        window: 4000,
        max_snapshots: 0,
        after_goal: AfterGoal::Leave,
        select: Select::Jsd,
        out: dir.path().join("eval"),
    })
    .expect("eval");
    assert!((report.dt_s - 0.1).abs() < 1e-9);
    assert_eq!(report.runs.len(), 3);
    let expert = report.algorithms.iter().find(|a| a.algorithm.contains("expert")).expect("expert row");
    let joint = expert.metrics.iter().find(|(k, _)| k.contains("joint")).map(|(_, v)| v).expect("joint JSD");
    println!("expert replay joint JSD on the Lanelet2 scene: {joint:?}");
    assert!(joint.mean.is_some_and(|m| m < 0.01), "the expert replayed in this scene should match its data: {joint:?}");
    assert!(dir.path().join("eval/eval.json").exists() && dir.path().join("eval/eval.md").exists());

    // the exported BC policy in the policy runtime and inside SUMO on the Lanelet2 scene
    let onnx = dir.path().join("bc/policy.onnx");
    let mut rt = vibe_policy::Runtime::load(&onnx, &scene_path).expect("the runtime loads the Lanelet2 policy");
    let window = prep.join("test.csv");
    let rec = vibe_policy::window::read_window(&window, &rt).unwrap();
    let rolled = vibe_policy::window::drive(&mut rt, &rec, true).unwrap();
    assert!(rolled.driven > 3, "{} vehicles driven", rolled.driven);
    let reference = dir.path().join("runtime.csv");
    vibe_policy::window::write(&reference, &rolled, "runtime").unwrap();
    let python = std::env::var("VIBE_PYTHON").unwrap_or_else(|_| "python3".into());
    let probe = std::process::Command::new(&python).args(["-c", "import sumo, traci, vibe_policy"]).output();
    if !probe.as_ref().is_ok_and(|o| o.status.success()) {
        assert!(!vibe_shared::testdata::in_ci(), "{python} cannot import sumo, traci and vibe_policy (scripts/setup)");
        eprintln!("skipped the SUMO part: {python} cannot import sumo, traci and vibe_policy; run scripts/setup");
        return;
    }
    let drive = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/sumo/drive.py");
    let o = std::process::Command::new(&python)
        .arg(drive)
        .args(["--policy".as_ref(), onnx.as_os_str(), "--scene".as_ref(), scene_path.as_os_str()])
        .args(["--window".as_ref(), window.as_os_str(), "--check".as_ref(), reference.as_os_str()])
        .args(["--out".as_ref(), dir.path().join("sumo.csv").as_os_str()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    println!("{stdout}");
    assert!(o.status.success(), "SUMO on the Lanelet2 scene: {}\n{stdout}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("0 in one only"), "{stdout}");
}
