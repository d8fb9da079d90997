use super::*;
use crate::track::boxes::centred_at;
use vibe_shared::ImagePoint;

fn det(frame: u32, x: f64, y: f64, class: Option<RoadUserClass>) -> Detection {
    Detection { frame, bbox: BBox::new(x, y, 40.0, 100.0), score: 0.9, class, ground: None }
}

#[test]
fn lifecycle_confirms_after_six_overlaps_backfills_and_deletes_after_max_missed() {
    let config = ViBeConfig::default().with_max_missed(3);
    let mut t = ViBeTracker::new(config, ImageSpace);
    for f in 1..=6 {
        assert!(t.update(f, &[det(f, 2.0 * f as f64, 0.0, None)]).is_empty(), "frame {f}: still tentative");
    }
    // the 7th frame is the 6th consecutive IOU association: confirmed, with its first six rows
    let out = t.update(7, &[det(7, 14.0, 0.0, None)]).to_vec();
    assert_eq!(out.iter().map(|r| (r.id, r.frame)).collect::<Vec<_>>(), (1..=7).map(|f| (1, f)).collect::<Vec<_>>());
    for f in 8..=10 {
        assert!(t.update(f, &[]).is_empty());
        assert_eq!(t.tracks[0].phase, Phase::Lost(f - 7));
    }
    // back after 3 missed frames, where the motion puts it: same id (stage 3)
    let out = t.update(11, &[det(11, 22.0, 0.0, None)]).to_vec();
    assert_eq!(out.iter().map(|r| (r.id, r.frame)).collect::<Vec<_>>(), [(1, 11)]);
    assert_eq!(t.stage_counts()[2], 1);
    for f in 12..=15 {
        t.update(f, &[]);
    }
    assert!(t.tracks.is_empty(), "deleted after more than max_missed frames");
}

#[test]
fn a_tentative_track_dies_on_its_first_miss_and_online_mode_reports_no_history() {
    let mut t = ViBeTracker::new(ViBeConfig { backfill: false, ..ViBeConfig::default() }, ImageSpace);
    t.update(1, &[det(1, 0.0, 0.0, None)]);
    t.update(2, &[]);
    assert!(t.tracks.is_empty());
    for f in 3..=8 {
        t.update(f, &[det(f, 0.0, 0.0, None)]);
    }
    let out = t.update(9, &[det(9, 0.0, 0.0, None)]).to_vec();
    assert_eq!(out.iter().map(|r| r.frame).collect::<Vec<_>>(), [9]);
}

#[test]
fn a_low_score_detection_continues_a_confirmed_track_but_starts_none() {
    let config = ViBeConfig { low_score: 0.6, ..ViBeConfig::default() }.with_max_missed(3);
    let scored = |f: u32, x: f64, score: f64| Detection { score, ..det(f, x, 0.0, None) };
    let mut t = ViBeTracker::new(config, ImageSpace);
    for f in 1..=7 {
        t.update(f, &[scored(f, 2.0 * f as f64, 0.9)]);
    }
    let id = t.update(8, &[scored(8, 16.0, 0.9)])[0].id;
    let before = t.stage_counts();
    for f in 9..=12 {
        let out = t.update(f, &[scored(f, 2.0 * f as f64, 0.55)]);
        assert_eq!(out.iter().map(|r| r.id).collect::<Vec<_>>(), [id], "frame {f}");
    }
    assert_eq!(t.stage_counts()[1] - before[1], 4, "counted as overlap matches");
    // low detections alone start nothing
    let mut fresh = ViBeTracker::new(config, ImageSpace);
    for f in 1..=10 {
        assert!(fresh.update(f, &[scored(f, 300.0, 0.55)]).is_empty());
    }
    assert!(fresh.tracks.is_empty());
}

#[test]
fn classes_are_tracked_apart() {
    let mut t = ViBeTracker::new(ViBeConfig::default(), ImageSpace);
    let (car, person) = (Some(RoadUserClass::Car), Some(RoadUserClass::Pedestrian));
    for f in 1..=10 {
        t.update(f, &[det(f, 0.0, 0.0, car)]);
    }
    // a pedestrian box exactly where the car was: a new track, the car's is lost
    for f in 11..=20 {
        let out = t.update(f, &[det(f, 0.0, 0.0, person)]).to_vec();
        assert!(out.iter().all(|r| r.class == person && r.id != 1), "frame {f}: {out:?}");
    }
}

/// One box walking right 2 px a frame: frame `f`'s only detection.
fn walker(f: u32) -> [Detection; 1] {
    [Detection {
        frame: f,
        bbox: BBox::new(100.0 + 2.0 * f64::from(f), 50.0, 20.0, 40.0),
        score: 0.9,
        class: None,
        ground: None,
    }]
}

#[test]
fn a_skipped_frame_keeps_tentative_tracks_and_counts_a_miss_for_confirmed_ones() {
    let config = ViBeConfig::default().with_max_missed(3);
    let det = walker;
    // tentative after 3 frames; a skipped frame keeps it, an empty update deletes it
    let (mut skipped, mut emptied) = (ViBeTracker::new(config, ImageSpace), ViBeTracker::new(config, ImageSpace));
    for f in 1..=3 {
        skipped.update(f, &det(f));
        emptied.update(f, &det(f));
    }
    skipped.skip_frame(4);
    let _ = emptied.update(4, &[]);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for f in 5..=12 {
        a.extend(skipped.update(f, &det(f)).iter().map(|r| (r.id, r.frame)));
        b.extend(emptied.update(f, &det(f)).iter().map(|r| (r.id, r.frame)));
    }
    assert!(skipped.tracks.len() == 1 && emptied.tracks.len() == 1);
    // the kept track is confirmed with its history from frame 1; the other one was born again
    // at frame 5 and reports (backfilled) from there
    assert!(a.iter().all(|&(id, _)| id == a[0].0), "{a:?}");
    assert_eq!(a.iter().map(|&(_, f)| f).min(), Some(1), "{a:?}");
    assert_eq!(b.iter().map(|&(_, f)| f).min(), Some(5), "{b:?}");
    // a confirmed track counts skipped frames as misses: deleted after max_missed of them
    for f in 13..=15 {
        skipped.skip_frame(f);
        assert_eq!(skipped.tracks.len(), 1, "lost, not deleted, after frame {f}");
    }
    skipped.skip_frame(16);
    assert!(skipped.tracks.is_empty());
}

#[test]
fn a_detection_without_a_feature_is_matched_by_overlap_not_vetoed() {
    let config = ViBeConfig { feature_dim: 2, max_cosine: 0.1, ..ViBeConfig::default() };
    let mut t = ViBeTracker::new(config, ImageSpace);
    let det = walker;
    let mut ids = Vec::new();
    for f in 1..=20 {
        // frames 10..=14 come without a feature (zeros: a family without a model)
        let feature = if (10..=14).contains(&f) { [0.0, 0.0] } else { [1.0, 0.0] };
        ids.extend(t.update_with_features(f, &det(f), &feature).iter().map(|r| r.id));
    }
    assert_eq!(ids.len(), 20, "every frame reported: {ids:?}");
    assert!(ids.iter().all(|&id| id == ids[0]), "{ids:?}");
    // frames 10..=14 by overlap (stage 2), the others by appearance
    assert_eq!(t.stage_counts(), [14, 5, 0]);
    // a feature that disagrees instead: stages 1 and 2 refuse frame 10 (stage 3 takes it, and
    // its feature joins the gallery, so 11..=14 match it by appearance)
    let mut t = ViBeTracker::new(config, ImageSpace);
    for f in 1..=20 {
        let feature = if (10..=14).contains(&f) { [0.0, 1.0] } else { [1.0, 0.0] };
        t.update_with_features(f, &det(f), &feature);
    }
    assert_eq!(t.stage_counts(), [18, 0, 1]);
}

#[test]
fn appearance_keeps_identities_through_a_crossing() {
    // two people cross; boxes coincide in the middle frames, features tell them apart
    let config = ViBeConfig { feature_dim: 2, ..ViBeConfig::default() };
    let mut t = ViBeTracker::new(config, ImageSpace);
    let mut ids = Vec::new();
    for f in 1..=30u32 {
        let x = f64::from(f);
        let dets = [det(f, 100.0 + 5.0 * x, 0.0, None), det(f, 250.0 - 5.0 * x, 0.0, None)];
        let out = t.update_with_features(f, &dets, &[1.0, 0.0, 0.0, 1.0]).to_vec();
        for r in out.iter().filter(|r| r.frame == f) {
            ids.push((r.id, r.bbox.x < 175.0, f));
        }
    }
    // before the crossing (f < 15) track 1 is left; afterwards it is right
    for &(id, left, f) in &ids {
        if f < 14 {
            assert_eq!(left, id == 1, "frame {f}");
        } else if f > 16 {
            assert_eq!(left, id == 2, "frame {f}: identities swapped");
        }
    }
    assert!(t.stage_counts()[0] > 0);
}

#[test]
fn the_ground_plane_runs_the_same_logic_in_metres() {
    // a toy camera: 50 pixels per metre, the box's bottom centre is the ground point
    let ground = GroundPlane {
        to_ground: |b: &BBox, _: Option<RoadUserClass>| {
            let p = b.bottom_centre();
            Some(GroundPoint::new(p.u / 50.0, p.v / 50.0))
        },
        to_image: |g: GroundPoint| Some(ImagePoint::new(50.0 * g.x, 50.0 * g.y)),
    };
    let mut t = ViBeTracker::new(ViBeConfig { frame_rate: 10.0, ..ViBeConfig::default() }, ground);
    let mut last = None;
    for f in 1..=20 {
        let out = t.update(f, &[det(f, 5.0 * f as f64, 0.0, None)]).to_vec();
        last = out.last().copied().or(last);
    }
    let r = last.unwrap();
    assert_eq!(r.id, 1);
    let g = r.ground.unwrap();
    assert!((g.x - (100.0 + 20.0) / 50.0).abs() < 0.05, "{g:?}");
    let (vx, vy) = r.velocity.unwrap();
    assert!((vx - 1.0).abs() < 0.05 && vy.abs() < 0.05, "5 px/frame at 10 Hz = 1 m/s: {vx} {vy}");
}

#[test]
fn no_panic_on_odd_input() {
    let mut t = ViBeTracker::new(ViBeConfig { capacity: 1, feature_dim: 3, ..ViBeConfig::default() }, ImageSpace);
    let weird = [
        Detection { frame: 1, bbox: BBox::new(0.0, 0.0, 0.0, 0.0), score: 0.5, class: None, ground: None },
        Detection { frame: 1, bbox: BBox::new(f64::NAN, 0.0, 1.0, 1.0), score: f64::NAN, class: None, ground: None },
        det(1, 0.0, 0.0, None),
        det(1, 0.0, 0.0, None),
    ];
    for f in 1..=40 {
        t.update(f, &weird);
        t.update_with_features(f, &weird, &[0.0; 12]);
        t.update_with_features(f, &weird, &[1.0; 5]);
    }
}

/// The observation-centric re-update: after a gap the filter is what it would have been had
/// the object been seen along the straight line from its last observation to the new one.
#[test]
fn the_re_update_is_the_filter_of_the_straight_line_over_the_gap() {
    let run = |reupdate: bool, gap: bool| {
        let mut t = ViBeTracker::new(ViBeConfig { reupdate, ..ViBeConfig::default() }, ImageSpace);
        for f in 1..=12 {
            t.update(f, &[det(f, 10.0 * f as f64, 0.0, None)]);
        }
        // unseen for three frames, or seen on the straight line to where it is in frame 16
        for f in 13..=15 {
            let seen = [det(f, 120.0 + 4.0 * f64::from(f - 12), 0.0, None)];
            t.update(f, if gap { &[] } else { &seen });
        }
        // it slowed to 4 px a frame: 16 px on in four frames
        assert_eq!(t.update(16, &[det(16, 136.0, 0.0, None)]).len(), 1, "re-found");
        (t.tracks[0].kf.position()[0], t.tracks[0].kf.velocity()[0])
    };
    let (re, seen, plain) = (run(true, true), run(false, false), run(false, true));
    assert!((re.0 - seen.0).abs() < 1e-9 && (re.1 - seen.1).abs() < 1e-9, "{re:?} vs {seen:?}");
    assert!((plain.0 - seen.0).abs() > 1e-6, "without the re-update the gap leaves a trace: {plain:?} vs {seen:?}");
    println!(
        "after the gap: re-update {re:?}, plain {plain:?} (position, velocity px/frame; the gap's 4, before it 10)"
    );
}

/// OC-SORT's momentum: of two detections overlapping a track's prediction equally, the one
/// along its observed direction of motion wins, whichever comes first.
#[test]
fn momentum_prefers_the_detection_along_the_motion() {
    let at = |f: u32, x: f64, y: f64| Detection {
        frame: f,
        bbox: BBox::new(x, y, 40.0, 100.0),
        score: 0.9,
        class: None,
        ground: None,
    };
    for along_first in [true, false] {
        let mut t = ViBeTracker::new(ViBeConfig { momentum: 0.2, ..ViBeConfig::default() }, ImageSpace);
        for f in 1..=12 {
            t.update(f, &[at(f, 10.0 * f as f64, 10.0 * f as f64)]);
        }
        // frame 13: where the filter expects the box centre, one detection 3 px on along the
        // diagonal and one 3 px across it: the same overlap with the expected box
        let (p, v) = (t.tracks[0].kf.position(), t.tracks[0].kf.velocity());
        let (cx, cy) = (p[0] + v[0], p[1] + v[1]);
        let (along, across) = (at(13, cx + 3.0 - 20.0, cy + 3.0 - 50.0), at(13, cx + 3.0 - 20.0, cy - 3.0 - 50.0));
        let dets = if along_first { [along, across] } else { [across, along] };
        let out = t.update(13, &dets).to_vec();
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].bbox, along.bbox, "along first: {along_first}");
    }
}

/// A ground plane of 1 m per 10 px across a 640 px wide image: boxes reaching either side edge
/// are clipped.
#[derive(Debug, Clone, Copy)]
struct FramedGround;

impl Projector for FramedGround {
    fn locate(&self, d: &Detection) -> Option<Located> {
        let c = d.bbox.centre();
        let clipped = d.bbox.x <= 0.0 || d.bbox.x + d.bbox.w >= 640.0;
        Some(Located { position: [c.u / 10.0, c.v / 10.0], unit: 1.5, clipped })
    }

    fn place(&self, last: &BBox, [x, y]: [f64; 2], _: Option<RoadUserClass>) -> BBox {
        centred_at(last, 10.0 * x, 10.0 * y)
    }

    fn on_ground(&self) -> bool {
        true
    }
}

/// A 40 px car driving right at 8 px (0.8 m) a frame, its box cut by the image's edges: the
/// frame is 0..640 px, so it is whole from frame 6 to 79 and clipped before and after.
fn entering_car(f: u32) -> Detection {
    let front = 8.0 * f as f64;
    let (left, right) = ((front - 40.0).max(0.0), front.min(640.0));
    Detection { frame: f, bbox: BBox::new(left, 100.0, right - left, 30.0), score: 0.9, class: None, ground: None }
}

#[test]
fn a_car_cut_by_the_image_border_reports_ground_only_where_its_box_is_whole() {
    let mut t = ViBeTracker::new(ViBeConfig::default(), FramedGround);
    let (mut rows, mut emitted) = (Vec::new(), Vec::new());
    for f in 1..=84 {
        let out = t.update(f, &[entering_car(f)]);
        emitted.extend(out.iter().map(|r| (r.frame, f)));
        rows.extend_from_slice(out);
    }
    let ground = |f: u32| rows.iter().find(|r| r.frame == f).and_then(|r| r.ground);
    let truth = |f: u32| (8.0 * f as f64 - 20.0) / 10.0;
    // entering: the visible part's centre runs ahead of the car; the rows are held until the
    // track has been whole for a confirmation's time, then placed back along its path
    for f in 1..=5 {
        let g = ground(f).expect("a ground point once settled");
        assert!(
            (g.x - truth(f)).abs() < 0.2,
            "frame {f}: {} vs {} m (the visible part's: {})",
            g.x,
            truth(f),
            (8.0 * f as f64 / 2.0) / 10.0
        );
    }
    // first whole at frame 6, settled five frames later: the held rows come out then
    assert!(emitted.iter().filter(|&&(r, _)| r <= 11).all(|&(_, at)| at == 11), "{emitted:?}");
    // the first whole box restarts the filter there: no trace of the clipped positions
    let g6 = ground(6).expect("whole at frame 6");
    assert!((g6.x - truth(6)).abs() < 1e-9, "restarted at the first whole box: {} vs {}", g6.x, truth(6));
    // within a second the speed is the car's (0.8 m a frame = 12 m/s at 15 Hz)
    let v = rows.iter().find(|r| r.frame == 20).and_then(|r| r.velocity).expect("velocity");
    assert!((v.0 - 12.0).abs() < 0.6, "speed {} m/s one second after entering", v.0);
    // leaving (box cut from frame 80): dead reckoning from the last whole box
    for f in 80..=84 {
        let g = ground(f).expect("ground while leaving");
        assert!((g.x - truth(f)).abs() < 0.3, "frame {f}: {} vs {} m", g.x, truth(f));
    }
    assert_eq!(rows.len(), 84, "one row a frame");
    // without the rule the clipped centre is reported: 1.6 m ahead of the car on frame 1
    let mut plain = ViBeTracker::new(ViBeConfig { border: false, ..ViBeConfig::default() }, FramedGround);
    let mut rows = Vec::new();
    for f in 1..=8 {
        rows.extend_from_slice(plain.update(f, &[entering_car(f)]));
    }
    let g1 = rows.iter().find(|r| r.frame == 1).and_then(|r| r.ground).expect("ground");
    assert!((g1.x - truth(1) - 1.6).abs() < 1e-9, "{} vs {}", g1.x, truth(1));
}
