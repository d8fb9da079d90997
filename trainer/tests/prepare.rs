//! `prepare` end to end through the library: known faults dropped with the right reason, splits
//! disjoint in time, the built-in expert's traffic passing almost whole.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use vibe_shared::formats::trajectory::{read_trajectories, write_trajectories, TrajectoryTable};
use vibe_shared::{RoadUserClass, TrajectoryPoint};
use vibe_trainer::prepare::{self, PrepareConfig, Reason, Smoothing};

fn point(track: u32, frame: u32, class: RoadUserClass, x: f64, y: f64, vx: f64) -> TrajectoryPoint {
    let (length, width) = class.footprint_m();
    TrajectoryPoint {
        track_id: track,
        frame_id: frame,
        timestamp_ms: i64::from(frame) * 100,
        agent_type: class,
        x,
        y,
        vx,
        vy: 0.0,
        psi_rad: 0.0,
        length,
        width,
    }
}

/// 60 s at 10 Hz: six clean cars on their own lanes, and five faulty tracks —
/// 7 jumps 15 m at frame 300; 8 and 9 drive into each other (boxes first touch at frame 150);
/// 10 loses 2 s of frames before frame 260; 11 is a "pedestrian" at 12 m/s.
pub fn faulty_fixture() -> Vec<TrajectoryPoint> {
    let mut pts = Vec::new();
    for car in 1..=6u32 {
        let (start, end) = (20 * car, 400 + 30 * car);
        for f in start..end {
            let t = f64::from(f - start) * 0.1;
            pts.push(point(car, f, RoadUserClass::Car, 8.0 * t, 5.0 * f64::from(car), 8.0));
        }
    }
    for f in 100..500u32 {
        let t = f64::from(f - 100) * 0.1;
        let jump = if f >= 300 { 15.0 } else { 0.0 };
        pts.push(point(7, f, RoadUserClass::Car, 6.0 * t + jump, 50.0, 6.0));
    }
    // 8 at 10 m/s from x = 0, 9 standing at x = 60: centres 4.5 m apart at t = 5.55 s (frame 155.5)
    for f in 100..200u32 {
        let t = f64::from(f - 100) * 0.1;
        pts.push(point(8, f, RoadUserClass::Car, 10.0 * t, 60.0, 10.0));
        pts.push(point(9, f, RoadUserClass::Car, 60.0, 60.0, 0.0));
    }
    for f in (200..420u32).filter(|f| !(240..260).contains(f)) {
        let t = f64::from(f - 200) * 0.1;
        pts.push(point(10, f, RoadUserClass::Car, 5.0 * t, 70.0, 5.0));
    }
    for f in 50..150u32 {
        let t = f64::from(f - 50) * 0.1;
        pts.push(point(11, f, RoadUserClass::Pedestrian, 12.0 * t, 80.0, 12.0));
    }
    pts.sort_by_key(|p| (p.frame_id, p.track_id));
    pts
}

fn write_fixture(dir: &Path, name: &str, pts: Vec<TrajectoryPoint>) -> PathBuf {
    let path = dir.join(name);
    write_trajectories(&path, &TrajectoryTable::from_points(pts)).unwrap();
    path
}

#[test]
fn known_faults_are_dropped_with_their_reason_and_frame() {
    let dir = tempfile::tempdir().unwrap();
    let input = write_fixture(dir.path(), "tracks.csv", faulty_fixture());
    let out = dir.path().join("out");
    let s = prepare::run(&[input], None, &out, &PrepareConfig::default()).unwrap();
    let by_track: BTreeMap<u32, &Reason> = s.dropped.iter().map(|d| (d.track_id, &d.reason)).collect();
    assert_eq!(by_track.keys().copied().collect::<BTreeSet<_>>(), BTreeSet::from([7, 8, 9, 10, 11]), "{by_track:?}");
    let Reason::Jump { frame: 300, metres } = by_track[&7] else { panic!("{:?}", by_track[&7]) };
    assert!((metres - 15.6).abs() < 1e-6, "{metres}");
    assert_eq!(by_track[&8], &Reason::Collision { frame: 156, other: 9 });
    assert_eq!(by_track[&9], &Reason::Collision { frame: 156, other: 8 });
    assert_eq!((by_track[&10].name(), by_track[&10].frame()), ("frame_gap", Some(260)));
    assert_eq!((by_track[&11].name(), by_track[&11].frame()), ("speed", Some(52)));
    assert_eq!(s.tracks_in, 11);
    assert_eq!(s.tracks_dropped, 5);
    assert_eq!(s.inputs[0].fps, 10.0);
    // the reports say the same
    let md = std::fs::read_to_string(out.join("prepare_report.md")).unwrap();
    assert!(md.contains("| 7 | car | 400 | jump | 300 |"), "{md}");
    assert!(md.contains("| 8 | car | 100 | collision | 156 | overlaps track 9 at frame 156 |"), "{md}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("prepare_summary.json")).unwrap()).unwrap();
    assert_eq!(json["tracks_dropped"], 5);
    assert_eq!(json["by_reason"]["collision"], 2);
    let d7 = json["dropped"].as_array().unwrap().iter().find(|d| d["track_id"] == 7).unwrap();
    assert_eq!((d7["reason"].as_str(), d7["frame"].as_u64()), (Some("jump"), Some(300)));
    // none of the dropped tracks is in any split; every clean track is
    let mut seen = BTreeSet::new();
    for name in prepare::SPLITS {
        let t = read_trajectories(&out.join(format!("{name}.csv"))).unwrap();
        seen.extend(t.points().map(|p| p.track_id));
    }
    assert_eq!(seen, (1..=6).collect());
}

fn frames_and_times(path: &Path) -> (BTreeSet<(u32, u32)>, i64, i64, u32, u32) {
    let t = read_trajectories(path).unwrap();
    let keys: BTreeSet<(u32, u32)> = t.points().map(|p| (p.track_id, p.frame_id)).collect();
    let ts: Vec<i64> = t.points().map(|p| p.timestamp_ms).collect();
    let fs: Vec<u32> = t.points().map(|p| p.frame_id).collect();
    let (lo, hi) = (*ts.iter().min().unwrap(), *ts.iter().max().unwrap());
    (keys, lo, hi, *fs.iter().min().unwrap(), *fs.iter().max().unwrap())
}

#[test]
fn splits_are_disjoint_in_time_and_keep_every_row_once() {
    let dir = tempfile::tempdir().unwrap();
    let pts: Vec<TrajectoryPoint> = faulty_fixture().into_iter().filter(|p| p.track_id <= 6).collect();
    let input = write_fixture(dir.path(), "clean.csv", pts.clone());
    let out = dir.path().join("out");
    let s = prepare::run(&[input], None, &out, &PrepareConfig::default()).unwrap();
    assert_eq!(s.tracks_dropped, 0);
    let parts: Vec<_> = prepare::SPLITS.iter().map(|n| frames_and_times(&out.join(format!("{n}.csv")))).collect();
    for w in parts.windows(2) {
        assert!(w[0].2 < w[1].1, "timestamps overlap: {} >= {}", w[0].2, w[1].1);
        assert!(w[0].4 < w[1].3, "frames overlap");
    }
    // frames 20..=579, 560 frames: train 20..=411 (392), validation 412..=495 (84), test 496..=579
    assert_eq!((parts[0].3, parts[0].4, parts[1].3, parts[1].4, parts[2].3, parts[2].4), (20, 411, 412, 495, 496, 579));
    let all: Vec<(u32, u32)> = parts.iter().flat_map(|p| p.0.iter().copied()).collect();
    let unique: BTreeSet<(u32, u32)> = all.iter().copied().collect();
    assert_eq!(all.len(), unique.len(), "a row in two splits");
    assert_eq!(unique, pts.iter().map(|p| (p.track_id, p.frame_id)).collect(), "every row kept once");
    assert!(s.tracks_cut >= 4, "{}", s.tracks_cut);
    // other fractions move the boundaries
    let cfg = PrepareConfig { fractions: [0.5, 0.25, 0.25], ..Default::default() };
    let input = dir.path().join("clean.csv");
    prepare::run(&[input], None, &out, &cfg).unwrap();
    assert_eq!(frames_and_times(&out.join("train.csv")).4, 299);
}

#[test]
fn several_inputs_are_laid_end_to_end_with_unique_ids() {
    let dir = tempfile::tempdir().unwrap();
    let pts: Vec<TrajectoryPoint> = faulty_fixture().into_iter().filter(|p| p.track_id <= 6).collect();
    let a = write_fixture(dir.path(), "a.csv", pts.clone());
    let b = write_fixture(dir.path(), "b.csv", pts);
    let out = dir.path().join("out");
    let s = prepare::run(&[a, b], None, &out, &PrepareConfig::default()).unwrap();
    assert_eq!(s.tracks_in, 12);
    let t = read_trajectories(&out.join("train.csv")).unwrap();
    assert_eq!(t.extra_columns, ["source_file", "source_track_id"]);
    let ids: BTreeSet<u32> = t.points().map(|p| p.track_id).collect();
    assert_eq!(ids.len(), 12, "both recordings' tracks, renumbered");
    let from_b: Vec<&TrajectoryPoint> =
        t.rows.iter().filter(|r| r.extra[0].ends_with("b.csv")).map(|r| &r.point).collect();
    let from_a_end = t.rows.iter().filter(|r| r.extra[0].ends_with("a.csv")).map(|r| r.point.timestamp_ms).max();
    let from_b_start = from_b.iter().map(|p| p.timestamp_ms).min();
    assert!(from_a_end.unwrap() + 10_000 <= from_b_start.unwrap(), "recordings overlap in time");
}

#[test]
fn smoothing_and_resampling_give_clean_10_hz_tracks() {
    let dir = tempfile::tempdir().unwrap();
    let traffic = vibe_trainer::synth::expert::simulate(vibe_trainer::synth::expert::ExpertConfig {
        duration_s: 120.0,
        ..Default::default()
    })
    .unwrap();
    let input = write_fixture(dir.path(), "expert.csv", traffic);
    let out = dir.path().join("out");
    let cfg = PrepareConfig {
        smoothing: Smoothing::SavitzkyGolay { window: 7 },
        resample_hz: Some(10.0),
        ..Default::default()
    };
    let s = prepare::run(&[input], None, &out, &cfg).unwrap();
    assert_eq!(s.inputs[0].fps, 15.0);
    let t = read_trajectories(&out.join("train.csv")).unwrap();
    for p in t.points() {
        assert_eq!(p.timestamp_ms, i64::from(p.frame_id) * 100, "{p:?}");
    }
    let speeds: Vec<f64> = t.points().map(|p| p.vx.hypot(p.vy)).collect();
    assert!(speeds.iter().all(|v| v.is_finite() && *v < 20.0));
}

#[test]
fn the_builtin_expert_passes_almost_whole() {
    let dir = tempfile::tempdir().unwrap();
    let mut fractions = Vec::new();
    for seed in [1, 2] {
        let cfg = vibe_trainer::synth::expert::ExpertConfig { seed, duration_s: 600.0, ..Default::default() };
        let traffic = vibe_trainer::synth::expert::simulate(cfg).unwrap();
        let input = write_fixture(dir.path(), &format!("expert{seed}.csv"), traffic);
        let scene = dir.path().join("scene.geojson");
        vibe_shared::formats::scene::write_scene(&scene, &vibe_trainer::synth::builtin::scene()).unwrap();
        let out = dir.path().join(format!("out{seed}"));
        let s = prepare::run(&[input], Some(&scene), &out, &PrepareConfig::default()).unwrap();
        assert!(s.tracks_in > 100, "{}", s.tracks_in);
        fractions.push(s.fraction_dropped);
        assert!(s.fraction_dropped <= 0.01, "seed {seed}: dropped {:?}", s.dropped);
    }
    println!("fraction of expert tracks dropped: {fractions:?}");
}

#[test]
fn a_car_through_the_island_is_off_road() {
    let dir = tempfile::tempdir().unwrap();
    let mut traffic = vibe_trainer::synth::expert::simulate(vibe_trainer::synth::expert::ExpertConfig {
        duration_s: 120.0,
        ..Default::default()
    })
    .unwrap();
    // a car straight across the roundabout, through the central island (an obstacle)
    let id = traffic.iter().map(|p| p.track_id).max().unwrap() + 1;
    for f in 30..150u32 {
        let mut p = point(id, f, RoadUserClass::Car, -60.0 + f64::from(f - 30) * 1.0 / 1.5, -2.0, 10.0);
        p.timestamp_ms = (f64::from(f) * 1000.0 / 15.0).round() as i64;
        traffic.push(p);
    }
    let input = write_fixture(dir.path(), "t.csv", traffic);
    let scene = dir.path().join("scene.geojson");
    vibe_shared::formats::scene::write_scene(&scene, &vibe_trainer::synth::builtin::scene()).unwrap();
    let out = dir.path().join("out");
    let s = prepare::run(std::slice::from_ref(&input), Some(&scene), &out, &PrepareConfig::default()).unwrap();
    let d: Vec<_> = s.dropped.iter().filter(|d| d.track_id == id).collect();
    assert_eq!(d.len(), 1, "{:?}", s.dropped);
    assert_eq!(d[0].reason.name(), "off_road", "{:?}", d[0]);
    // without the scene there is no off-road check
    let s = prepare::run(&[input], None, &out, &PrepareConfig::default()).unwrap();
    assert!(s.dropped.iter().all(|d| d.track_id != id || d.reason.name() != "off_road"));
}

#[test]
fn extreme_ids_and_timestamps_give_results_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let cases: Vec<Vec<TrajectoryPoint>> = vec![
        // the last frame ids a file can hold
        (0..100u32).map(|i| point(u32::MAX, u32::MAX - 99 + i, RoadUserClass::Car, f64::from(i), 0.0, 10.0)).collect(),
        // timestamps at the ends of i64, two recordings' worth in one track
        (0..4u32)
            .map(|i| {
                let mut p = point(1, i, RoadUserClass::Car, 0.0, 0.0, 0.0);
                p.timestamp_ms = if i % 2 == 0 { i64::MIN + i64::from(i) } else { i64::MAX - i64::from(i) };
                p
            })
            .collect(),
        // huge coordinates
        (0..50u32).map(|i| point(2, i, RoadUserClass::Bus, 1e300 * f64::from(i), -1e300, 1e300)).collect(),
    ];
    for (k, pts) in cases.into_iter().enumerate() {
        let a = write_fixture(dir.path(), &format!("x{k}.csv"), pts);
        let b = write_fixture(dir.path(), "clean.csv", faulty_fixture());
        for cfg in [
            PrepareConfig::default(),
            PrepareConfig {
                resample_hz: Some(7.0),
                smoothing: Smoothing::MovingAverage { window: 5 },
                ..Default::default()
            },
            PrepareConfig { fps: Some(1000.0), ..Default::default() },
        ] {
            let _ = prepare::run(std::slice::from_ref(&a), None, &out, &cfg);
            let _ = prepare::run(&[a.clone(), b.clone()], None, &out, &cfg);
        }
    }
}
