use super::*;
use crate::synth::builtin;
use crate::synth::expert::{simulate, ExpertConfig};

fn traffic(seconds: f64, seed: u64) -> Vec<TrajectoryPoint> {
    simulate(ExpertConfig { seed, duration_s: seconds, ..ExpertConfig::default() }).unwrap()
}

fn agent(id: u32, class: RoadUserClass, at: Vector2<f64>, psi: f64) -> TrajectoryPoint {
    let (length, width) = class.footprint_m();
    TrajectoryPoint {
        track_id: id,
        frame_id: 1,
        timestamp_ms: 0,
        agent_type: class,
        x: at.x,
        y: at.y,
        vx: 0.0,
        vy: 0.0,
        psi_rad: psi,
        length,
        width,
    }
}

/// The camera's viewing direction on the ground (unit) and its foot point.
fn ground_axis(cam: &Camera) -> (Vector2<f64>, Vector2<f64>) {
    let axis = cam.rotation.inverse() * Vector3::new(0.0, 0.0, 1.0);
    let c = cam.centre();
    (Vector2::new(axis.x, axis.y).normalize(), Vector2::new(c.x, c.y))
}

#[test]
fn without_faults_every_seen_agent_is_detected_with_its_projected_3d_box() {
    let cam = builtin::camera();
    let points = traffic(60.0, 3);
    let cfg = VcamConfig { faults: Faults::NONE, ..VcamConfig::default() };
    let out = run(&cam, &points, &cfg).unwrap();
    let r = monotonic_radius(&cam.distortion, LENS_SEARCH_LIMIT);
    let mut checked = 0;
    for f in &out.frames {
        assert_eq!(f.detections.len(), f.truth.len(), "frame {}", f.frame);
        for s in &f.truth {
            assert_eq!(s.fate, Fate::Detected);
            let p = points.iter().find(|p| p.track_id == s.track_id && p.frame_id == f.frame).unwrap();
            // the reference: the bounding box of the eight corners, projected one by one
            let (mut x1, mut y1, mut x2, mut y2) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
            for c in box_corners(p) {
                let q = cam.project(&c).unwrap();
                (x1, y1, x2, y2) = (x1.min(q.u), y1.min(q.v), x2.max(q.u), y2.max(q.v));
            }
            let want = clip(&BBox::from_corners(x1, y1, x2, y2), 1280.0, 720.0).unwrap();
            let d = f.detections.iter().find(|d| d.source == Some(s.track_id)).unwrap();
            assert_eq!(d.row.bbox, want, "track {} frame {}", s.track_id, f.frame);
            assert_eq!(d.row.class(), Some(p.agent_type));
            assert_eq!(s.bbox, want);
            assert!(project_box(&cam, p, r).is_ok());
            checked += 1;
        }
    }
    assert!(checked > 1000, "only {checked} detections checked");
    assert_eq!(out.stats.false_positives + out.stats.missed + out.stats.occluded + out.stats.confused, 0);
    // a box's height grows with its class height: a 3-D box, not a flat footprint
    let f = &out.frames[out.frames.len() / 2];
    assert!(f.truth.iter().all(|s| s.bbox.h > 4.0));
}

#[test]
fn an_agent_fully_behind_a_nearer_one_is_missed() {
    let cam = builtin::camera();
    let (dir, foot) = ground_axis(&cam);
    let across = dir.y.atan2(dir.x) + std::f64::consts::FRAC_PI_2;
    // a bus broadside 20 m out, a pedestrian 3 m behind it on the same ray
    let bus = agent(1, RoadUserClass::Bus, foot + dir * 20.0, across);
    let ped = agent(2, RoadUserClass::Pedestrian, foot + dir * 23.0, 0.0);
    // and a car off to the side, in the clear
    let side = Vector2::new(-dir.y, dir.x);
    let car = agent(3, RoadUserClass::Car, foot + dir * 25.0 + side * 12.0, 0.0);
    let cfg = VcamConfig { faults: Faults { occlusion: 0.6, ..Faults::NONE }, ..VcamConfig::default() };
    let mut vcam = VirtualCamera::new(cam, cfg).unwrap();
    let (view, unseen) = vcam.frame(1, &[ped, car, bus]);
    assert!(unseen.is_empty());
    let by_id = |id: u32| view.truth.iter().find(|s| s.track_id == id).unwrap();
    assert_eq!(by_id(2).covered, 1.0, "the pedestrian is entirely inside the bus's box");
    assert_eq!(by_id(2).fate, Fate::Occluded);
    assert_eq!(by_id(1).covered, 0.0, "nothing is nearer than the bus");
    assert_eq!(by_id(1).fate, Fate::Detected);
    assert_eq!(by_id(3).fate, Fate::Detected);
    let sources: Vec<Option<u32>> = view.detections.iter().map(|d| d.source).collect();
    assert_eq!(sources.len(), 2);
    assert!(sources.contains(&Some(1)) && sources.contains(&Some(3)));
    // with occlusion misses off both are detected; the order of the input does not matter
    let cfg = VcamConfig { faults: Faults::NONE, ..VcamConfig::default() };
    let (view, _) = VirtualCamera::new(cam, cfg).unwrap().frame(1, &[bus, car, ped]);
    assert_eq!(view.detections.len(), 3);
    // the pedestrian in front of the bus is not occluded, and the bus is only partly
    let ped_front = agent(2, RoadUserClass::Pedestrian, foot + dir * 17.0, 0.0);
    let (view, _) = VirtualCamera::new(cam, VcamConfig::default()).unwrap().frame(1, &[bus, ped_front]);
    let p = view.truth.iter().find(|s| s.track_id == 2).unwrap();
    let b = view.truth.iter().find(|s| s.track_id == 1).unwrap();
    assert_eq!(p.covered, 0.0);
    assert!(b.covered > 0.0 && b.covered < 0.3, "bus covered {}", b.covered);
}

#[test]
fn agents_behind_the_camera_or_outside_the_image_are_dropped_and_boxes_clipped() {
    let cam = builtin::camera();
    let (dir, foot) = ground_axis(&cam);
    let behind = agent(1, RoadUserClass::Car, foot - dir * 10.0, 0.0);
    let side = Vector2::new(-dir.y, dir.x);
    let far_out = agent(2, RoadUserClass::Car, foot + dir * 5.0 + side * 60.0, 0.0);
    let vcam = VirtualCamera::new(cam, VcamConfig::default()).unwrap();
    assert_eq!(vcam.sight(&behind), Err(Unseen::Behind));
    assert_eq!(vcam.sight(&far_out), Err(Unseen::OutOfImage));
    // walk a car across the left border: its box is clipped at u = 0 while it is seen
    let mut clipped = 0;
    for k in 0..200 {
        let a = agent(3, RoadUserClass::Car, foot + dir * 30.0 + side * (k as f64 * 0.25), 0.3);
        if let Ok(b) = vcam.sight(&a) {
            assert!(b.x >= 0.0 && b.y >= 0.0 && b.x + b.w <= 1280.0 && b.y + b.h <= 720.0);
            let full = project_box(&cam, &a, vcam.max_radius).unwrap();
            if full.x < 0.0 || full.x + full.w > 1280.0 {
                clipped += 1;
                assert!(b.area() >= 0.3 * full.area() - 1e-9);
            }
        }
    }
    assert!(clipped > 0, "the walk never crossed the border");
}

#[test]
fn same_seed_same_output_and_the_faults_happen_at_their_rates() {
    let cam = builtin::camera();
    let points = traffic(120.0, 5);
    let cfg = VcamConfig { seed: 9, ..VcamConfig::default() };
    let a = run(&cam, &points, &cfg).unwrap();
    let b = run(&cam, &points, &cfg).unwrap();
    assert_eq!(a, b);
    assert_eq!(format!("{:?}", a.detection_rows()), format!("{:?}", b.detection_rows()));
    let c = run(&cam, &points, &VcamConfig { seed: 10, ..cfg }).unwrap();
    assert_ne!(a.detection_rows(), c.detection_rows());
    assert_eq!(a.gt_rows(), c.gt_rows(), "the ground truth does not depend on the seed");

    let s = a.stats;
    let first = points.iter().map(|p| p.frame_id).min().unwrap();
    assert_eq!(s.frames, 1800 - first as usize + 1);
    assert_eq!(s.states, points.len());
    assert_eq!(s.seen + s.behind + s.out_of_image, s.states);
    assert_eq!(s.detected + s.occluded + s.missed, s.seen);
    let not_occluded = (s.seen - s.occluded) as f64;
    let miss = s.missed as f64 / not_occluded;
    assert!((miss - DEFAULT_MISS_RATE).abs() < 0.01, "miss rate {miss}");
    let fp = s.false_positives as f64 / s.frames as f64;
    assert!((fp - DEFAULT_FALSE_POSITIVES).abs() < 0.03, "false positives per frame {fp}");
    let confused = s.confused as f64 / s.detected as f64;
    assert!((confused - DEFAULT_CONFUSION).abs() < 0.01, "confusion {confused}");
    assert!(s.occluded > 0, "a roundabout's traffic occludes itself sometimes");
    // jitter: the boxes move by about 3 % of their size, and not more
    let mut rel = Vec::new();
    for f in &a.frames {
        for d in &f.detections {
            let Some(id) = d.source else { continue };
            let t = f.truth.iter().find(|s| s.track_id == id).unwrap();
            if t.bbox.x > 1.0 && t.bbox.x + t.bbox.w < 1279.0 && t.bbox.y > 1.0 && t.bbox.y + t.bbox.h < 719.0 {
                rel.push((d.row.bbox.x - t.bbox.x) / t.bbox.w);
            }
        }
    }
    let rms = (rel.iter().map(|r| r * r).sum::<f64>() / rel.len() as f64).sqrt();
    assert!((rms - DEFAULT_JITTER).abs() < 0.005, "jitter rms {rms}");
    // every detection is a valid MOTChallenge row inside the image
    for r in a.detection_rows() {
        assert!(r.bbox.w > 0.0 && r.bbox.h > 0.0 && r.bbox.x >= 0.0 && r.bbox.x + r.bbox.w <= 1280.0);
        assert!(r.class().is_some() && r.score > 0.0 && r.score < 1.0);
    }
}

#[test]
fn covered_fraction_is_the_area_of_the_union() {
    let t = BBox::new(0.0, 0.0, 10.0, 10.0);
    assert_eq!(covered_fraction(&t, &[]), 0.0);
    assert_eq!(covered_fraction(&t, &[BBox::new(-5.0, -5.0, 30.0, 30.0)]), 1.0);
    // two overlapping halves: left half and a middle band; union = 50 + 25 = 75
    let left = BBox::new(-1.0, -1.0, 6.0, 12.0);
    let band = BBox::new(2.5, 0.0, 5.0, 10.0);
    assert!((covered_fraction(&t, &[left, band]) - 0.75).abs() < 1e-12);
    assert!((covered_fraction(&t, &[band, left, left]) - 0.75).abs() < 1e-12);
    assert_eq!(covered_fraction(&t, &[BBox::new(20.0, 0.0, 5.0, 5.0)]), 0.0);
    // four quarters cover it all
    let q = |x, y| BBox::new(x, y, 5.0, 5.0);
    assert!((covered_fraction(&t, &[q(0.0, 0.0), q(5.0, 0.0), q(0.0, 5.0), q(5.0, 5.0)]) - 1.0).abs() < 1e-12);
}

#[test]
fn bad_settings_and_inputs_are_refused() {
    let cam = builtin::camera();
    let bad = [
        Faults { jitter: -0.1, ..Faults::default() },
        Faults { occlusion: 1.5, ..Faults::default() },
        Faults { miss_rate: f64::NAN, ..Faults::default() },
        Faults { false_positives: 1e9, ..Faults::default() },
        Faults { confusion: 2.0, ..Faults::default() },
    ];
    for f in bad {
        assert!(VirtualCamera::new(cam, VcamConfig { faults: f, ..VcamConfig::default() }).is_err(), "{f:?}");
    }
    let p = agent(1, RoadUserClass::Car, Vector2::new(0.0, 0.0), 0.0);
    let e = run(&cam, &[p, p], &VcamConfig::default()).unwrap_err();
    assert!(format!("{e}").contains("track 1 has two states in frame 1"), "{e}");
    assert!(run(&cam, &[], &VcamConfig::default()).is_err());
    let far = TrajectoryPoint { frame_id: u32::MAX, ..p };
    assert!(format!("{}", run(&cam, &[p, far], &VcamConfig::default()).unwrap_err()).contains("frames 1 to"));
    // a traffic file that starts at frame 0 is shifted to MOTChallenge's 1-based frames
    let out = run(&cam, &[TrajectoryPoint { frame_id: 0, ..p }], &VcamConfig::default()).unwrap();
    assert_eq!((out.frame_offset, out.frames[0].frame), (1, 1));
}

#[test]
fn the_command_writes_detections_and_ground_truth_and_names_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let w =
        crate::synth::files::write_builtin(dir.path(), ExpertConfig { duration_s: 20.0, ..ExpertConfig::default() })
            .unwrap();
    let traffic = w.paths.iter().find(|p| p.ends_with("trajectories.csv")).unwrap().clone();
    let camera = w.paths.iter().find(|p| p.ends_with("camera.toml")).unwrap().clone();
    let args = VcamArgs {
        traffic: traffic.clone(),
        camera: camera.clone(),
        out: dir.path().join("det.txt"),
        gt: Some(dir.path().join("gt.txt")),
        seen: Some(dir.path().join("seen.csv")),
        seed: 1,
        jitter: DEFAULT_JITTER,
        occlusion: DEFAULT_OCCLUSION,
        miss_rate: DEFAULT_MISS_RATE,
        false_positives: DEFAULT_FALSE_POSITIVES,
        confusion: DEFAULT_CONFUSION,
        no_faults: false,
    };
    let out = run_files(&args).unwrap();
    use vibe_shared::formats::mot::{read_mot, MotKind};
    let det = read_mot(&dir.path().join("det.txt"), MotKind::Detections).unwrap();
    let gt = read_mot(&dir.path().join("gt.txt"), MotKind::Tracks).unwrap();
    assert_eq!(det, out.detection_rows());
    assert_eq!(gt, out.gt_rows());
    assert!(gt.iter().all(|r| r.class().is_some() && (0.0..=1.0).contains(&r.extra[1])));
    let seen = read_trajectories(&dir.path().join("seen.csv")).unwrap();
    assert_eq!(seen.rows.len(), gt.len());
    let mut keys: Vec<(i64, u32)> = seen.points().map(|p| (i64::from(p.track_id), p.frame_id)).collect();
    let mut want: Vec<(i64, u32)> = gt.iter().map(|r| (r.id, r.frame)).collect();
    keys.sort_unstable();
    want.sort_unstable();
    assert_eq!(keys, want, "the metres ground truth has the image ground truth's rows");
    // a broken camera file and a broken traffic file are named
    let broken = dir.path().join("broken.toml");
    std::fs::write(&broken, "not = [toml").unwrap();
    let e = run_files(&VcamArgs { camera: broken, ..args.clone() }).unwrap_err();
    assert!(format!("{e:#}").contains("broken.toml"), "{e:#}");
    let csv = dir.path().join("bad.csv");
    std::fs::write(&csv, "track_id,frame_id\n1,x\n").unwrap();
    let e = run_files(&VcamArgs { traffic: csv, ..args.clone() }).unwrap_err();
    assert!(format!("{e:#}").contains("bad.csv"), "{e:#}");
    let e = run_files(&VcamArgs { miss_rate: 3.0, ..args }).unwrap_err();
    assert!(format!("{e:#}").contains("miss rate"), "{e:#}");
}
