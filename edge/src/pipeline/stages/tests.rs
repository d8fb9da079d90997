use super::*;

#[test]
fn gaps_count_lost_items_per_publisher() {
    let mut g = Gaps::default();
    assert_eq!(g.lost(1, 0), 0);
    assert_eq!(g.lost(1, 1), 0);
    assert_eq!(g.lost(1, 5), 3);
    // a restarted publisher starts again at 0: not a loss
    assert_eq!(g.lost(2, 0), 0);
    assert_eq!(g.lost(2, 2), 1);
}

fn camera(rotation: &str, translation: &str) -> vibe_calib::Camera {
    let text = format!(
        "[image]\nwidth = 768\nheight = 576\n[intrinsics]\nfx = 800.0\nfy = 800.0\ncx = 384.0\ncy = 288.0\n\
             [pose]\nrotation = {rotation}\ntranslation = {translation}\n"
    );
    let file = vibe_shared::formats::camera::parse_camera(&text, std::path::Path::new("cam.toml")).unwrap();
    vibe_calib::Camera::from_file(&file)
}

#[test]
fn detections_get_the_trackers_ground_point() {
    use crate::track::run::camera_ground;
    use vibe_shared::BBox;
    // 20 m up, looking straight down: image centre = the origin, 800 px = 20 m
    let down = camera("[[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]", "[0.0, 0.0, 20.0]");
    let person = BBox::new(374.0, 248.0, 20.0, 40.0); // feet at the image centre
    let g = ground_point(&down, &person, Some(RoadUserClass::Pedestrian));
    assert!(g[0].abs() < 1e-4 && g[1].abs() < 1e-4, "{g:?}");
    // the same point the tracker's projector locates, for every class and unknown
    for class in [Some(RoadUserClass::Pedestrian), Some(RoadUserClass::Car), Some(RoadUserClass::Bicycle), None] {
        let b = BBox::new(500.0, 100.0, 60.0, 50.0);
        let d = vibe_shared::Detection { frame: 1, bbox: b, score: 0.9, class, ground: None };
        let located = camera_ground(&down).locate(&d).unwrap().position;
        let g = ground_point(&down, &b, class);
        assert!((f64::from(g[0]) - located[0]).abs() < 1e-4 && (f64::from(g[1]) - located[1]).abs() < 1e-4);
    }
    // a camera 5 m up looking at the horizon: a box whose feet are above the horizon line
    // (v < cy) does not reach the ground
    let level = camera("[[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]", "[0.0, 5.0, 0.0]");
    let below = ground_point(&level, &BBox::new(374.0, 300.0, 20.0, 40.0), Some(RoadUserClass::Pedestrian));
    assert!(below[0].is_finite() && below[1] > 0.0, "in front of the camera: {below:?}");
    let above = ground_point(&level, &BBox::new(374.0, 100.0, 20.0, 40.0), Some(RoadUserClass::Pedestrian));
    assert!(above[0].is_nan() && above[1].is_nan(), "{above:?}");
    let broken = ground_point(&down, &BBox::new(f64::NAN, 0.0, 1.0, 1.0), None);
    assert!(broken[0].is_nan());
}

/// One pedestrian box walking right at `speed` px a frame, seen in `frames` (1-based MOT
/// frames), through the ViBe tracker fed as the tracker stage feeds it: the ids it got.
fn walk(frames: &[u32], speed: f64, step_gaps: bool) -> Vec<(u32, u32)> {
    walk_ticks(frames, speed, step_gaps, 1.0)
}

/// As [`walk`], on a tracker clock of `tick` source frames.
fn walk_ticks(frames: &[u32], speed: f64, step_gaps: bool, tick: f64) -> Vec<(u32, u32)> {
    use vibe_shared::{BBox, Detection};
    let config = ViBeConfig { frame_rate: 10.0, ..ViBeConfig::default() }.with_max_missed(10);
    let mut t = ViBeTracker::new(config, ImageSpace);
    let mut ids = Vec::new();
    let mut last: Option<u64> = None;
    for &f in frames {
        let frame = u64::from(f - 1);
        if let (Some(l), true) = (last, step_gaps) {
            step_over_gap(&mut t, l, frame, tick, u64::from(config.max_missed()) + 1);
        }
        last = Some(frame);
        let b = BBox::new(100.0 + speed * f64::from(f), 200.0, 40.0, 80.0);
        let d = [Detection { frame: f, bbox: b, score: 0.9, class: Some(RoadUserClass::Pedestrian), ground: None }];
        ids.extend(t.update(f, &d).iter().filter(|r| r.frame == f).map(|r| (f, r.id)));
    }
    ids
}

#[test]
fn the_tracker_steps_over_frames_it_never_saw() {
    // frames 1..=20, then 21..=26 dropped before the tracker, then 27..=40
    let seen: Vec<u32> = (1..=20).chain(27..=40).collect();
    let stepped = walk(&seen, 8.0, true);
    let after: Vec<u32> = stepped.iter().filter(|(f, _)| *f >= 27).map(|&(_, id)| id).collect();
    let before: Vec<u32> = stepped.iter().filter(|(f, _)| *f <= 20).map(|&(_, id)| id).collect();
    assert!(!before.is_empty() && !after.is_empty(), "{stepped:?}");
    assert!(after.iter().chain(&before).all(|&id| id == before[0]), "one identity across the gap: {stepped:?}");
    // fed as if the frames were consecutive, the filter predicts one frame ahead where six
    // passed, and the walker comes back under a new id
    let naive = walk(&seen, 8.0, false);
    let naive_ids: std::collections::BTreeSet<u32> = naive.iter().map(|&(_, id)| id).collect();
    assert!(naive_ids.len() > 1, "the test needs a gap the naive feed cannot bridge: {naive:?}");
    // a gap longer than max_missed (10) deletes the track, as it would in real time
    let long: Vec<u32> = (1..=20).chain(33..=50).collect();
    let ids: std::collections::BTreeSet<u32> = walk(&long, 0.0, true).iter().map(|&(_, id)| id).collect();
    assert_eq!(ids.len(), 2, "{ids:?}");
    // the gap is counted, the steps are capped
    let mut t = ViBeTracker::new(ViBeConfig::default(), ImageSpace);
    assert_eq!(step_over_gap(&mut t, 5, 6, 1.0, 3), 0);
    assert_eq!(step_over_gap(&mut t, 5, 1_000_000, 1.0, 3), 999_994);
}

#[test]
fn paced_frames_are_ticks_and_only_missing_ticks_are_stepped() {
    // 10 fps paced to 5 Hz: a tick is 2 source frames; 30 → 12 Hz: 2.5
    assert_eq!(tracker_clock(10.0, 5.0), (5.0, 2.0));
    assert_eq!(tracker_clock(30.0, 12.0), (12.0, 2.5));
    assert_eq!(tracker_clock(10.0, 0.0), (10.0, 1.0));
    assert_eq!(tracker_clock(10.0, 25.0), (10.0, 1.0), "pacing above the source's rate skips nothing");
    let mut t = ViBeTracker::new(ViBeConfig::default(), ImageSpace);
    // 30 → 12 Hz admits every 2nd or 3rd frame: no tick missed; a paced frame dropped: one
    assert_eq!(step_over_gap(&mut t, 10, 12, 2.5, 31), 0);
    assert_eq!(step_over_gap(&mut t, 12, 15, 2.5, 31), 0);
    assert_eq!(step_over_gap(&mut t, 15, 20, 2.5, 31), 1);
    // every other frame, as pacing to half the rate gives: the walker is confirmed and keeps
    // one identity; stepped a tick per skipped frame too, since a frame nobody saw does not
    // delete a tentative track (`FrameTracker::skip`; an empty update would, every time)
    let paced: Vec<u32> = (1..=60).step_by(2).collect();
    for tick in [2.0, 1.0] {
        let ids: std::collections::BTreeSet<u32> =
            walk_ticks(&paced, 4.0, true, tick).iter().map(|&(_, id)| id).collect();
        assert_eq!(ids.len(), 1, "tick {tick}: {ids:?}");
    }
    // and a paced frame dropped on the way (frames 21..=31 never arrive): one identity
    let dropped: Vec<u32> = paced.iter().copied().filter(|f| !(21..=31).contains(f)).collect();
    let ids: std::collections::BTreeSet<u32> = walk_ticks(&dropped, 4.0, true, 2.0).iter().map(|&(_, id)| id).collect();
    assert_eq!(ids.len(), 1, "{ids:?}");
}

#[test]
fn a_file_keeps_its_stream_identity() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.avi"), dir.path().join("b.avi"));
    std::fs::write(&a, b"1234").unwrap();
    std::fs::write(&b, b"1234").unwrap();
    let id = |p: &std::path::Path| stream_id(&SourceSpec::File(p.to_path_buf()));
    assert_eq!(id(&a), id(&a));
    assert_ne!(id(&a), id(&b));
    assert!(Stage::parse("tracker") == Some(Stage::Tracker) && Stage::parse("x").is_none());
}

#[test]
fn every_tracker_key_of_the_configuration_reaches_the_tracker() {
    let t = crate::config::TrackerSection {
        camera: String::new(),
        confirm_s: 0.5,
        max_lost_s: 2.0,
        low_score: 0.3,
        backfill: false,
        border: false,
    };
    let v = super::tracker::vibe_config(&t);
    assert_eq!((v.confirm_s, v.max_lost_s, v.low_score, v.backfill, v.border), (0.5, 2.0, 0.3, false, false));
}

#[test]
fn each_stage_reads_its_settings_from_its_own_keys() {
    let text = "[source]\nvideo = \"in/cam.mp4\"\nwidth = 640\nheight = 360\nrate_hz = 12.5\nmax_frames = 99\n\
                loop_file = true\nrealtime = true\n[pipeline]\nservice_prefix = \"box7/\"\nframe_buffer = 5\n\
                batch_buffer = 10\nstall_timeout_ms = 1500\n[export]\ndir = \"out\"\nmot_detections = true\n\
                [tracker]\ncamera = \"cam.toml\"\nconfirm_s = 0.5\n";
    let cfg = crate::config::parse(text, std::path::Path::new("/box/edge.toml")).unwrap();
    let ports = Ports::of(&cfg);
    assert_eq!((ports.service("frames"), ports.frame_buffer, ports.batch_buffer), (cfg.service("frames"), 5, 10));
    assert_eq!(ports.service("tracks"), "box7/tracks");
    let s = SourceSettings::of(&cfg);
    assert_eq!(s.spec, SourceSpec::File("/box/in/cam.mp4".into()));
    assert_eq!((s.size, s.rate_hz, s.max_frames, s.loop_file, s.realtime), (Some((640, 360)), 12.5, 99, true, true));
    assert_eq!((s.window, s.export_window, s.stall), (4, 5, Duration::from_millis(1500)));
    assert_eq!(s.export_dir, std::path::PathBuf::from("/box/out"));
    let d = DetectorSettings::of(&cfg);
    assert_eq!((d.consumers, d.camera.as_deref()), (2, Some(std::path::Path::new("/box/cam.toml"))));
    assert!(d.embedder.is_none());
    let t = TrackerSettings::of(&cfg).unwrap();
    assert_eq!((t.vibe.confirm_s, t.rate_hz, t.camera), (0.5, 12.5, d.camera));
    let e = ExporterSettings::of(&cfg);
    assert!(e.options.mot_detections && e.dir == s.export_dir);
    // the smallest queues the file allows: frames as decoded, one frame ahead and two behind
    let text = "[source]\nvideo = \"a.mp4\"\n[export]\ntrajectories = false\nmot = true\n[pipeline]\nframe_buffer = 2\nbatch_buffer = 2\n";
    let bare = crate::config::parse(text, std::path::Path::new("/b/e.toml"));
    let s = SourceSettings::of(&bare.unwrap());
    assert_eq!((s.size, s.window, s.export_window), (None, 1, 2));
}
