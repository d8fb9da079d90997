//! The trackers on four real MOT15 sequences (SORT's Faster R-CNN detections), scored with the
//! project's metrics against MOT15 ground truth (MOTChallenge conventions: ground-truth rows with
//! conf < 1 dropped, a match needs IoU ≥ 0.5).
//!
//! Checks that our SORT reproduces the reference SORT numbers of ../shared/data/README.md (which
//! validates the detection → tracker → metrics path), and that the ViBe tracker, with its one
//! default parameter set, beats the reference SORT IDF1 on every sequence and our SORT by at
//! least 5 points overall. `-- --nocapture` prints the table that BENCHMARKS.md shows.

use std::path::Path;

use vibe_edge::track::run::{detections_by_frame, track_image_space, RunOptions, TrackerKind};
use vibe_edge::track::ViBeConfig;
use vibe_shared::formats::mot::{read_mot, MotKind, MotRow};
use vibe_shared::metrics::{boxes, evaluate, Counts, IouMatcher, Metrics};
use vibe_shared::testdata::require;

#[path = "common/pets.rs"]
mod pets;

/// Sequence, and the reference SORT IDF1, MOTA (both %) and ID switches from the data README.
const SEQUENCES: [(&str, f64, f64, usize); 4] = [
    ("TUD-Campus", 60.7, 62.7, 6),
    ("TUD-Stadtmitte", 73.5, 71.7, 10),
    ("KITTI-17", 71.1, 60.2, 9),
    ("PETS09-S2L1", 35.1, 61.9, 103),
];

/// Metrics per sequence (in `SEQUENCES` order), then overall.
fn score(data: &Path, options: &RunOptions) -> Vec<Metrics> {
    let mut all = Vec::new();
    for (seq, ..) in SEQUENCES {
        let dir = data.join(seq);
        let dets = detections_by_frame(&read_mot(&dir.join("det/det.txt"), MotKind::Detections).unwrap());
        let tracks = track_image_space(&dets, options, |_, _| {});
        let hyp: Vec<MotRow> = tracks.iter().map(MotRow::from_track).collect();
        let gt = read_mot(&dir.join("gt/gt.txt"), MotKind::Tracks).unwrap();
        all.push(evaluate(&IouMatcher::MOTCHALLENGE, &boxes(&gt, Some(1.0)), &boxes(&hyp, None)).unwrap());
    }
    let overall = Counts::merge(&all);
    all.iter().chain([&overall]).map(Metrics::from_counts).collect()
}

fn print_table(name: &str, metrics: &[Metrics]) {
    for ((seq, ..), m) in SEQUENCES.iter().map(|s| (s.0, ())).chain([("OVERALL", ())]).zip(metrics) {
        println!(
            "| {name} | {seq} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} |",
            100.0 * m.idf1,
            100.0 * m.idp,
            100.0 * m.idr,
            100.0 * m.mota,
            m.num_switches,
            m.num_unique_tracks
        );
    }
}

#[test]
fn vibe_beats_sort_on_mot15_and_our_sort_reproduces_the_reference() {
    let Some(data) = require("data/mot15/train", "vibe_beats_sort_on_mot15_and_our_sort_reproduces_the_reference")
    else {
        return;
    };
    let run = |kind, vibe, interpolate| RunOptions { kind, vibe, interpolate };
    let default = ViBeConfig::default();
    let sort = score(&data, &run(TrackerKind::Sort, default, 0));
    let vibe = score(&data, &run(TrackerKind::ViBe, default, 0));
    println!("| tracker | sequence | IDF1 | IDP | IDR | MOTA | ID sw. | NT |");
    println!("|---|---|---|---|---|---|---|---|");
    print_table("ViBe (ours)", &vibe);
    print_table("ViBe + interpolation ≤ 10", &score(&data, &run(TrackerKind::ViBe, default, 10)));
    print_table(
        "ViBe strictly online",
        &score(&data, &run(TrackerKind::ViBe, ViBeConfig { backfill: false, ..default }, 0)),
    );
    print_table("IOU tracker (ours)", &score(&data, &run(TrackerKind::Iou, default, 0)));
    print_table("SORT (ours)", &sort);

    for ((seq, idf1, mota, switches), m) in SEQUENCES.iter().zip(&sort) {
        assert!((100.0 * m.idf1 - idf1).abs() <= 0.5, "{seq}: our SORT IDF1 {:.2} vs reference {idf1}", 100.0 * m.idf1);
        assert!((100.0 * m.mota - mota).abs() <= 0.5, "{seq}: our SORT MOTA {:.2} vs reference {mota}", 100.0 * m.mota);
        assert!(
            m.num_switches.abs_diff(*switches) <= 1,
            "{seq}: our SORT {} ID switches vs reference {switches}",
            m.num_switches
        );
    }
    for ((seq, idf1, ..), m) in SEQUENCES.iter().zip(&vibe) {
        assert!(100.0 * m.idf1 > *idf1, "{seq}: ViBe IDF1 {:.2} not above SORT's {idf1}", 100.0 * m.idf1);
    }
    let (ours, theirs) = (100.0 * vibe[4].idf1, 100.0 * sort[4].idf1);
    assert!(ours >= theirs + 5.0, "overall ViBe IDF1 {ours:.2} is not 5 points above SORT's {theirs:.2}");
}

/// PETS09-S2L1 on the ground plane: a camera calibrated from 12 ground-truth feet (frames 1, 200,
/// 400, 600, as the calibration benchmark does), the ViBe tracker in metres against the same
/// tracker in pixels. Scored in the image (IoU ≥ 0.5) and on the ground (≤ 1 m, ground truth
/// columns 8–9; image-space tracks are mapped through the same camera).
#[test]
fn pets_on_the_ground_plane() {
    use vibe_calib::BoxAnchor;
    use vibe_edge::track::run::{camera_ground, track_detections};
    use vibe_shared::metrics::{ground_points, GroundMatcher, Observation};
    use vibe_shared::RoadUserClass;

    let Some(dir) = require("data/mot15/train/PETS09-S2L1", "pets_on_the_ground_plane") else { return };
    let camera = pets::calibrated_camera(&dir);
    let dets = detections_by_frame(&read_mot(&dir.join("det/det.txt"), MotKind::Detections).unwrap());
    let gt = read_mot(&dir.join("gt/gt.txt"), MotKind::Tracks).unwrap();
    let options = RunOptions::default();
    let in_pixels = track_image_space(&dets, &options, |_, _| {});
    let in_metres = track_detections(&dets, &options, camera_ground(&camera), |_, _| {});
    let ground = GroundMatcher::new(1.0).unwrap();
    println!("| PETS09-S2L1, ViBe | IDF1 (image) | MOTA (image) | ID sw. (image) | IDF1 (ground, 1 m) | MOTA (ground) | NT |");
    println!("|---|---|---|---|---|---|---|");
    let mut image_idf1 = Vec::new();
    for (name, tracks) in [("image space", &in_pixels), ("ground plane", &in_metres)] {
        let hyp: Vec<MotRow> = tracks.iter().map(MotRow::from_track).collect();
        let boxes_m = Metrics::from_counts(
            &evaluate(&IouMatcher::MOTCHALLENGE, &boxes(&gt, Some(1.0)), &boxes(&hyp, None)).unwrap(),
        );
        let points: Vec<Observation<_>> = tracks
            .iter()
            .filter_map(|t| {
                let g = t.ground.or_else(|| {
                    camera.box_to_ground(&t.bbox, RoadUserClass::Pedestrian, BoxAnchor::BottomCentre).ok()
                })?;
                Some(Observation { frame: t.frame, id: i64::from(t.id), object: g })
            })
            .collect();
        let ground_m = Metrics::from_counts(&evaluate(&ground, &ground_points(&gt, Some(1.0)), &points).unwrap());
        println!(
            "| {name} | {:.1} | {:.1} | {} | {:.1} | {:.1} | {} |",
            100.0 * boxes_m.idf1,
            100.0 * boxes_m.mota,
            boxes_m.num_switches,
            100.0 * ground_m.idf1,
            100.0 * ground_m.mota,
            boxes_m.num_unique_tracks
        );
        image_idf1.push(100.0 * boxes_m.idf1);
    }
    assert!(in_metres.iter().all(|t| t.ground.is_some() && t.velocity.is_some()));
    assert!(
        image_idf1[1] > SEQUENCES[3].1,
        "ground-plane ViBe IDF1 {:.2} not above SORT's {}",
        image_idf1[1],
        SEQUENCES[3].1
    );
}
