//! The built-in scene's files: written through the shared writers and read back; the true
//! camera recovered by the calibration from the landmarks; the edge grid's ray casts and
//! point-in-road tests against brute force.

use vibe_calib::{solve, Camera, SolveOptions};
use vibe_shared::formats::camera::read_camera;
use vibe_shared::formats::landmarks::read_landmarks;
use vibe_shared::formats::scene::read_scene;
use vibe_shared::formats::trajectory::read_trajectories;
use vibe_shared::rng::SplitMix64;
use vibe_shared::GroundPoint;
use vibe_trainer::sim::grid::{EdgeGrid, EdgeKind};
use vibe_trainer::synth::builtin;
use vibe_trainer::synth::expert::ExpertConfig;
use vibe_trainer::synth::files::{write_builtin, CAMERA_FILE, LANDMARKS_FILE, SCENE_FILE, TRAJECTORIES_FILE};

#[test]
fn builtin_files_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = ExpertConfig { seed: 3, duration_s: 60.0, ..ExpertConfig::default() };
    let w = write_builtin(dir.path(), cfg).unwrap();
    assert_eq!(w.paths.len(), 4);
    let scene = read_scene(&dir.path().join(SCENE_FILE)).unwrap();
    assert_eq!(scene, builtin::scene());
    assert_eq!(scene.road.len(), 1);
    assert_eq!(scene.crosswalks.len(), 4);
    assert_eq!(scene.exits.iter().map(|e| e.id).collect::<Vec<_>>(), vec![1, 2, 3, 4]);
    let cam = Camera::from_file(&read_camera(&dir.path().join(CAMERA_FILE)).unwrap());
    let truth = builtin::camera();
    assert!((cam.centre() - truth.centre()).norm() < 1e-9);
    assert_eq!(cam.distortion.k1, -0.3);
    let lms = read_landmarks(&dir.path().join(LANDMARKS_FILE)).unwrap();
    assert_eq!(lms.len(), w.landmarks);
    for l in &lms {
        let p = truth.project_ground(l.ground, 0.0).unwrap();
        assert!((p.u - l.image.u).abs() < 1e-9 && (p.v - l.image.v).abs() < 1e-9, "{}", l.name);
    }
    let table = read_trajectories(&dir.path().join(TRAJECTORIES_FILE)).unwrap();
    assert_eq!(table.points().cloned().collect::<Vec<_>>(), w.points);
    // every car stays on the road
    let grid = EdgeGrid::new(&scene, 2.0).unwrap();
    for p in table.points().filter(|p| p.agent_type.is_vehicle()) {
        assert!(
            grid.inside(GroundPoint::new(p.x, p.y), EdgeKind::Road),
            "car {} off the road at frame {}",
            p.track_id,
            p.frame_id
        );
    }
}

#[test]
fn calibration_recovers_the_true_camera_from_the_landmarks() {
    let truth = builtin::camera();
    let lms = builtin::landmarks(&truth);
    assert!(lms.len() >= 16, "{} landmarks", lms.len());
    let cal = solve(&lms, truth.image, &SolveOptions::default()).unwrap();
    // ground error over a grid of pixels that see the ground within 40 m of the pole
    let mut worst: f64 = 0.0;
    let mut n = 0;
    for i in 1..16 {
        for j in 1..9 {
            let px = vibe_shared::ImagePoint::new(1280.0 * i as f64 / 16.0, 720.0 * j as f64 / 9.0);
            let Ok(g) = truth.pixel_to_ground(px, 0.0) else { continue };
            if g.distance(builtin::POLE) > 40.0 {
                continue;
            }
            let e = cal.camera.pixel_to_ground(px, 0.0).unwrap();
            worst = worst.max(e.distance(g));
            n += 1;
        }
    }
    assert!(n > 40, "{n} test pixels");
    assert!(worst < 1e-6, "worst ground error {worst} m (rms {} px)", cal.rms_px);
    assert!((cal.camera.distortion.k1 + 0.3).abs() < 1e-6, "k1 {}", cal.camera.distortion.k1);
}

#[test]
fn ray_casts_and_inside_tests_match_brute_force() {
    let scene = builtin::scene();
    let grid = EdgeGrid::new(&scene, 2.0).unwrap();
    let mut rng = SplitMix64::new(9);
    let kinds = [EdgeKind::Road, EdgeKind::Crosswalk, EdgeKind::Obstacle];
    let mut hits = 0;
    for k in 0..20_000 {
        let o = GroundPoint::new(rng.range(-70.0, 70.0), rng.range(-70.0, 70.0));
        let angle = rng.range(-4.0, 4.0);
        let range = rng.range(1.0, 120.0);
        let kind = kinds[k % 3];
        let (a, b) = (grid.cast(o, angle, range, kind), grid.cast_brute_force(o, angle, range, kind));
        match (a, b) {
            (Some(x), Some(y)) => {
                assert!((x - y).abs() < 1e-9, "{o:?} {angle} {kind:?}: {x} vs {y}");
                hits += 1;
            }
            (None, None) => {}
            _ => panic!("{o:?} {angle} {range} {kind:?}: grid {a:?}, brute force {b:?}"),
        }
        let inside = grid.inside(o, EdgeKind::Road);
        assert_eq!(inside, scene.road[0].contains(o), "{o:?}");
        assert_eq!(grid.on_road(o), inside && !scene.obstacles.iter().any(|p| p.contains(o)));
    }
    assert!(hits > 2000, "{hits} hits");
    // axis-parallel rays and rays from outside the grid
    for angle in [0.0, std::f64::consts::FRAC_PI_2, std::f64::consts::PI, -std::f64::consts::FRAC_PI_2] {
        for o in [GroundPoint::new(0.0, 0.0), GroundPoint::new(-200.0, 2.0), GroundPoint::new(3.0, 200.0)] {
            assert_eq!(
                grid.cast(o, angle, 500.0, EdgeKind::Road),
                grid.cast_brute_force(o, angle, 500.0, EdgeKind::Road)
            );
        }
    }
    // from the centre eastwards the island's edge is 8 m away
    assert!((grid.cast(GroundPoint::new(0.0, 0.0), 0.0, 100.0, EdgeKind::Road).unwrap() - 8.0).abs() < 1e-9);
}

/// `vibe-sim` tests its LiDAR on a copy of the built-in roundabout (it cannot build it: the
/// synthetic world lives here); the copy must be the scene the trainer builds, to the byte.
#[test]
fn the_simulator_crates_copy_of_the_roundabout_is_the_builtin_scene() {
    let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../sim/tests/fixtures/roundabout.geojson");
    let copy = std::fs::read_to_string(&fixture).unwrap();
    let built = vibe_shared::formats::scene::format_scene(&builtin::scene()).unwrap();
    assert!(
        copy == built,
        "{} differs from builtin::scene(): rewrite it with `vibe-train scene builtin`",
        fixture.display()
    );
}
