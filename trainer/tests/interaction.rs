//! Issue 22: a real-format recording (the INTERACTION layout, a Lanelet2 map) through the whole
//! LfD path. The fixture (`tests/fixtures/interaction`, written by its `make.py`) holds each
//! failure real recordings showed: overlapping and merging lanelets, a car queued beside its
//! lanelet, a car that starts off the surface, a road that ends inside the map's bounding box,
//! a track that ends before its exit line, and tracks cut by a window.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use vibe_shared::formats::lanelet2::{read_lanelet2, ImportOptions};
use vibe_shared::formats::trajectory::{read_trajectories, write_trajectories, TrajectoryTable};
use vibe_shared::{GroundPoint, TrajectoryPoint};
use vibe_trainer::eval::metrics::samples;
use vibe_trainer::eval::protocol::{simulate, AfterGoal, ExpertDriver};
use vibe_trainer::sim::grid::EdgeKind;
use vibe_trainer::sim::lidar::{LidarConfig, ScanBuffer};
use vibe_trainer::sim::record::Recording;
use vibe_trainer::sim::world::{Goal, SceneIndex, SimConfig};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/interaction").join(name)
}

fn points() -> Vec<TrajectoryPoint> {
    read_trajectories(&fixture("vehicle_tracks_000.csv")).unwrap().points().copied().collect()
}

fn index() -> Arc<SceneIndex> {
    let scene = read_lanelet2(&fixture("map.osm"), &ImportOptions::default()).unwrap().scene;
    Arc::new(SceneIndex::new(scene, LidarConfig::default()).unwrap())
}

fn recording(points: &[TrajectoryPoint], scene: &SceneIndex) -> Arc<Recording> {
    Arc::new(
        Recording::with_checks(points, Default::default(), Some((&scene.grid, scene.offroad_tolerance_m))).unwrap(),
    )
}

fn run(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_vibe-train")).args(args).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{args:?}\n{text}\n{}", String::from_utf8_lossy(&out.stderr));
    text
}

/// Failure 1: a point inside two overlapping lanelets is on the road, and the LiDAR sees the
/// surface's boundary, not the bound between two lanes.
#[test]
fn overlapping_lanelets_are_one_surface() {
    let scene = index();
    // the lanes, the merge lane and the branch are one polygon; the parking area another
    assert_eq!(scene.scene.road.len(), 2, "{:?}", scene.scene.road.len());
    // inside L1a and the merging L3 (their overlap), inside L2 and the branch L5
    for p in [GroundPoint::new(50.0, 0.5), GroundPoint::new(21.0, 6.0), GroundPoint::new(59.0, 2.0)] {
        assert!(scene.grid.on_road(p), "{p:?}");
    }
    assert!(!scene.grid.on_road(GroundPoint::new(50.0, 12.0)));
    // north from the middle of L1a: the first road edge is the kerb of L2 at y = 7, not the
    // marking at y = 3.5 between the lanes
    let d = scene.grid.cast(GroundPoint::new(40.0, 1.75), std::f64::consts::FRAC_PI_2, 30.0, EdgeKind::Road);
    assert!((d.unwrap() - 5.25).abs() < 1e-6, "{d:?}");
    let mut buf = ScanBuffer::new(scene.lidar.config());
    let mut out = vec![0.0f32; scene.lidar.scan_len()];
    scene.lidar.scan(GroundPoint::new(40.0, 1.75), 0.0, 0.0, 0.0, &[], None, &mut buf, &mut out);
    let beams = scene.lidar.config().beams;
    let left = out[beams / 4] as f64 * scene.lidar.config().range; // channel 0, beam 90° left
    assert!((left - 5.25).abs() < 1e-4, "{left}");
}

/// Failure 6: exits where roads end, wherever that is in the map's bounding box; every recorded
/// vehicle's last position maps to an exit.
#[test]
fn exits_are_found_where_roads_end_inside_the_bounding_box() {
    let imported = read_lanelet2(&fixture("map.osm"), &ImportOptions::default()).unwrap();
    assert_eq!(imported.report.exits, vec![(1, vec![2002, 2003]), (2, vec![2005])], "{}", imported.report.summary());
    let scene = index();
    let cfg = SimConfig::default();
    let rec = recording(&points(), &scene);
    for t in &rec.tracks {
        let last = t.states.last().unwrap().position();
        let (goal, reach) = scene.goal_and_reach(last, &cfg);
        assert!(matches!(goal, Goal::Exit(_)), "track {} ends at {last:?}, goal {goal:?}", t.id);
        assert!(scene.goal_nearest(goal, last).distance(last) <= reach);
    }
}

/// Failures 3 and 4: the whole recording loads (a car queued beside its lanelet, one starting
/// 1.6 m off the surface: simulated, counted), and its replay scores as the data: no goal
/// failure, no collision (the recorded boxes never overlap), the data's own off-road rate.
#[test]
fn a_replay_scores_as_the_data() {
    let scene = index();
    let pts = points();
    let rec = recording(&pts, &scene);
    assert_eq!(rec.starts_off_road, vec![6], "only track 6 starts beyond the 1 m tolerance");
    let rolled = simulate(
        &scene,
        &rec,
        SimConfig::default(),
        AfterGoal::Leave,
        rec.first_frame,
        rec.frames(),
        &mut ExpertDriver,
    )
    .unwrap();
    let vehicles = rec.tracks.len();
    assert_eq!((rolled.driven, rolled.finished, rolled.failed), (vehicles, vehicles, 0));
    let data = samples(&pts, &scene, rec.dt);
    let sim = samples(&rolled.points, &scene, rec.dt);
    assert_eq!(data.vehicles_collided, 0, "the fixture's boxes never overlap");
    assert_eq!(sim.vehicles_collided, 0);
    assert_eq!(sim.vehicles_offroad, data.vehicles_offroad);
    assert_eq!(sim.offroad_steps, data.offroad_steps);
    // track 6 is off-road for its first frames (beyond the tolerance); track 4, queued 0.8 m
    // beside its lanelet, is not
    assert_eq!(data.vehicles_offroad, 1);
}

/// Failure 4's single-vehicle window: the one vehicle is counted.
#[test]
fn a_window_of_one_vehicle_counts_it() {
    let scene = index();
    let window: Vec<TrajectoryPoint> = points().into_iter().filter(|p| p.frame_id < 30).collect();
    let rec = recording(&window, &scene);
    assert_eq!(rec.tracks.len(), 1);
    let rolled = simulate(
        &scene,
        &rec,
        SimConfig::default(),
        AfterGoal::Leave,
        rec.first_frame,
        rec.frames(),
        &mut ExpertDriver,
    )
    .unwrap();
    assert_eq!((rolled.driven, rolled.finished, rolled.failed), (1, 1, 0));
}

/// Failures 2 and 5, and the whole path: import, prepare with a zero test fraction, train a few
/// epochs, eval with the baselines, rollout of a window cut out of the recording.
#[test]
fn prepare_train_eval_rollout_on_a_lanelet2_scene() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).display().to_string();
    let map = fixture("map.osm").display().to_string();
    let tracks = fixture("vehicle_tracks_000.csv").display().to_string();
    let text = run(&["scene", "import-lanelet2", "--map", &map, "--out", &d("scene.geojson")]);
    assert!(text.contains("2 exits"), "{text}");
    let text = run(&[
        "prepare",
        "--tracks",
        &tracks,
        "--scene",
        &d("scene.geojson"),
        "--split",
        "0.85,0.15,0",
        "--out",
        &d("prep"),
    ]);
    assert!(text.contains("dropped 0 of 8"), "{text}");
    assert!(!dir.path().join("prep/test.csv").exists(), "a zero fraction writes no file");
    std::fs::write(
        d("cfg.toml"),
        "[run]\nepochs = 2\ninteractions_per_epoch = 64\ncheckpoint_every = 1\nmax_expert_pairs = 2000\n",
    )
    .unwrap();
    run(&[
        "train",
        "--algo",
        "bc",
        "--scene",
        &d("scene.geojson"),
        "--train",
        &d("prep/train.csv"),
        "--config",
        &d("cfg.toml"),
        "--out",
        &d("run"),
    ]);
    let text = run(&[
        "eval",
        "--scene",
        &d("scene.geojson"),
        "--test",
        &d("prep/validation.csv"),
        "--run",
        &d("run"),
        "--run",
        "builtin:expert",
        "--run",
        "builtin:cv",
        "--run",
        "builtin:linear",
        "--out",
        &d("eval"),
    ]);
    for label in ["expert", "cv", "linear"] {
        assert!(text.contains(label), "{label}: {text}");
    }
    // a window cut out of the recording: tracks run across both of its ends
    let cut: Vec<TrajectoryPoint> = points().into_iter().filter(|p| (100..250).contains(&p.frame_id)).collect();
    write_trajectories(&dir.path().join("window.csv"), &TrajectoryTable::from_points(cut)).unwrap();
    let rollout = |policy: &str| {
        run(&[
            "rollout",
            "--scene",
            &d("scene.geojson"),
            "--window",
            &d("window.csv"),
            "--policy",
            policy,
            "--out",
            &d("rollout.csv"),
        ])
    };
    for policy in ["builtin:expert", "builtin:cv", "builtin:linear"] {
        let text = rollout(policy);
        if policy == "builtin:expert" {
            assert!(text.contains("collision rate 0.000"), "{text}");
            assert!(text.contains("goal failures 0 of 6"), "{text}");
        }
    }
    let text = rollout(&d("run"));
    assert!(text.contains("goal failures"), "{text}");
}
