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
use vibe_shared::mot_metrics::{boxes, evaluate, Counts, IouMatcher, Metrics};
use vibe_shared::testdata::require;

#[path = "common/pets.rs"]
mod pets;

/// Sequence, the reference SORT IDF1, MOTA (both %) and ID switches from the data README, and
/// the sequence's frame rate (MOT15's seqinfo: TUD 25, KITTI 10, PETS09 7 fps).
const SEQUENCES: [(&str, f64, f64, usize, f64); 4] = [
    ("TUD-Campus", 60.7, 62.7, 6, 25.0),
    ("TUD-Stadtmitte", 73.5, 71.7, 10, 25.0),
    ("KITTI-17", 71.1, 60.2, 9, 10.0),
    ("PETS09-S2L1", 35.1, 61.9, 103, 7.0),
];

/// The counts of one tracker run over detections `det` scored against `gt`, at `fps`.
fn counts(det: &[MotRow], gt: &[MotRow], options: &RunOptions, fps: f64) -> Counts {
    let options = RunOptions { vibe: ViBeConfig { frame_rate: fps, ..options.vibe }, ..*options };
    let tracks = track_image_space(&detections_by_frame(det), &options, |_, _| {});
    let hyp: Vec<MotRow> = tracks.iter().map(MotRow::from_track).collect();
    evaluate(&IouMatcher::MOTCHALLENGE, &boxes(gt, Some(1.0)), &boxes(&hyp, None)).unwrap()
}

/// A sequence's detections and ground truth.
fn load(data: &Path, seq: &str) -> (Vec<MotRow>, Vec<MotRow>) {
    let dir = data.join(seq);
    (
        read_mot(&dir.join("det/det.txt"), MotKind::Detections).unwrap(),
        read_mot(&dir.join("gt/gt.txt"), MotKind::Tracks).unwrap(),
    )
}

/// Metrics per sequence (in `SEQUENCES` order, each at its own frame rate), then overall.
fn score(data: &Path, options: &RunOptions) -> Vec<Metrics> {
    let all: Vec<Counts> = SEQUENCES
        .iter()
        .map(|&(seq, .., fps)| {
            let (det, gt) = load(data, seq);
            counts(&det, &gt, options, fps)
        })
        .collect();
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
    let run = |kind, vibe, interpolate_s| RunOptions { kind, vibe, interpolate_s };
    let default = ViBeConfig::default();
    let sort = score(&data, &run(TrackerKind::Sort, default, 0.0));
    let vibe = score(&data, &run(TrackerKind::ViBe, default, 0.0));
    println!("| tracker | sequence | IDF1 | IDP | IDR | MOTA | ID sw. | NT |");
    println!("|---|---|---|---|---|---|---|---|");
    print_table("ViBe (ours)", &vibe);
    print_table("ViBe + interpolation ≤ 0.5 s", &score(&data, &run(TrackerKind::ViBe, default, 0.5)));
    print_table(
        "ViBe strictly online",
        &score(&data, &run(TrackerKind::ViBe, ViBeConfig { backfill: false, ..default }, 0.0)),
    );
    print_table("IOU tracker (ours)", &score(&data, &run(TrackerKind::Iou, default, 0.0)));
    print_table("SORT (ours)", &sort);
    print_table("ByteTrack (ours, its MOT17 settings)", &score(&data, &run(TrackerKind::ByteTrack, default, 0.0)));
    print_table("OC-SORT (ours, its repository's defaults)", &score(&data, &run(TrackerKind::OcSort, default, 0.0)));

    for ((seq, idf1, mota, switches, _), m) in SEQUENCES.iter().zip(&sort) {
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
    use vibe_shared::mot_metrics::{ground_points, GroundMatcher, Observation};
    use vibe_shared::RoadUserClass;

    let Some(dir) = require("data/mot15/train/PETS09-S2L1", "pets_on_the_ground_plane") else { return };
    let camera = pets::calibrated_camera(&dir);
    let dets = detections_by_frame(&read_mot(&dir.join("det/det.txt"), MotKind::Detections).unwrap());
    let gt = read_mot(&dir.join("gt/gt.txt"), MotKind::Tracks).unwrap();
    let options = RunOptions {
        vibe: ViBeConfig { frame_rate: SEQUENCES[3].4, ..ViBeConfig::default() },
        ..RunOptions::default()
    };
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

/// The variants every sequence is scored on: as filmed, filmed by a moving camera (the same
/// seeded pan / zoom applied to detections and ground truth), and at half its frame rate.
const VARIANTS: [&str; 3] = ["static", "moving camera", "half rate"];

/// Detections, ground truth and frame rate of variant `v` of a sequence.
fn variant(det: &[MotRow], gt: &[MotRow], fps: f64, v: usize) -> (Vec<MotRow>, Vec<MotRow>, f64) {
    use vibe_edge::track::variants::{every_kth_frame, extent_centre, CameraMotion, CameraPath};
    match v {
        0 => (det.to_vec(), gt.to_vec(), fps),
        1 => {
            let frames = gt.iter().chain(det).map(|r| r.frame).max().unwrap_or(0);
            let path = CameraPath::new(&CameraMotion::default(), fps, frames, extent_centre(gt));
            (path.apply_rows(det), path.apply_rows(gt), fps)
        }
        _ => (every_kth_frame(det, 2), every_kth_frame(gt, 2), fps / 2.0),
    }
}

/// The protocol's grid: the first this many of [`candidates`].
const PROTOCOL_GRID: usize = 16;

/// The candidate settings of the protocol: BYTE's low-score association (off, or below
/// ByteTrack's 0.6) × coasting time × stage 3's shrinking radius (on or off), with everything
/// else at its default.
fn candidates() -> Vec<(String, ViBeConfig)> {
    let mut out = Vec::new();
    // the third run's grid (stated before it ran): the second run's 16 × confirmation after
    // 1/3 or 2/3 s × OC-SORT's observation-centric re-update off / on
    for reupdate in [false, true] {
        for confirm_s in [1.0 / 3.0, 2.0 / 3.0] {
            for low_score in [0.0, 0.6] {
                for lost in [0.5, 1.0, 2.0, 4.0] {
                    for (radius, name) in [(1.0, "shrinking radius"), (f64::INFINITY, "χ² gate only")] {
                        let byte = if low_score > 0.0 { format!(", BYTE < {low_score}") } else { String::new() };
                        let confirm = if confirm_s > 0.5 { ", confirm 2/3 s" } else { "" };
                        let oru = if reupdate { ", re-update" } else { "" };
                        out.push((
                            format!("max_lost_s {lost}, {name}{byte}{confirm}{oru}"),
                            ViBeConfig {
                                max_lost_s: lost,
                                nn_radius: radius,
                                low_score,
                                confirm_s,
                                reupdate,
                                ..ViBeConfig::default()
                            },
                        ));
                    }
                }
            }
        }
    }
    out
}

/// Leave one sequence out: for each of the four sequences, the setting with the best
/// box-weighted IDF1 over the *other three* (all three variants of each) is chosen and reported
/// on the held-out sequence's variants, beside SORT and beside the session-4 tracker (lifetimes
/// in frames: confirmed after 5, deleted after 30 missed, at any frame rate; no radius). Chosen
/// on all four, the protocol must pick `ViBeConfig::default()`: the default is what the
/// protocol chose, not a value tuned on one sequence.
#[test]
fn leave_one_sequence_out() {
    let Some(data) = require("data/mot15/train", "leave_one_sequence_out") else { return };
    let cands = candidates();
    // counts[s][v][c]: sequence s, variant v, candidate c
    let mut counts_by: Vec<Vec<Vec<Counts>>> = Vec::new();
    let mut sort_by: Vec<Vec<Counts>> = Vec::new();
    let mut frames_by: Vec<Vec<Counts>> = Vec::new();
    let mut byte_by: Vec<Vec<Counts>> = Vec::new();
    let mut oc_by: Vec<Vec<Counts>> = Vec::new();
    let mut mom_by: Vec<Vec<Counts>> = Vec::new();
    for &(seq, .., fps) in &SEQUENCES {
        let (det, gt) = load(&data, seq);
        let (mut per_v, mut sort_v, mut frames_v, mut byte_v) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut oc_v, mut mom_v) = (Vec::new(), Vec::new());
        for v in 0..VARIANTS.len() {
            let (d, g, rate) = variant(&det, &gt, fps, v);
            per_v.push(
                cands
                    .iter()
                    .map(|(_, c)| counts(&d, &g, &RunOptions { vibe: *c, ..RunOptions::default() }, rate))
                    .collect(),
            );
            sort_v.push(counts(&d, &g, &RunOptions { kind: TrackerKind::Sort, ..RunOptions::default() }, rate));
            byte_v.push(counts(&d, &g, &RunOptions { kind: TrackerKind::ByteTrack, ..RunOptions::default() }, rate));
            oc_v.push(counts(&d, &g, &RunOptions { kind: TrackerKind::OcSort, ..RunOptions::default() }, rate));
            // ablation outside the grid: the default with OC-SORT's momentum at its inertia 0.2
            let momentum = ViBeConfig { momentum: 0.2, ..ViBeConfig::default() };
            mom_v.push(counts(&d, &g, &RunOptions { vibe: momentum, ..RunOptions::default() }, rate));
            // session 4: 5 and 30 frames whatever the rate, no shrinking radius, no BYTE stage
            let legacy = ViBeConfig {
                confirm_s: 5.0 / rate,
                max_lost_s: 30.0 / rate,
                nn_radius: f64::INFINITY,
                low_score: 0.0,
                ..ViBeConfig::default()
            };
            frames_v.push(counts(&d, &g, &RunOptions { vibe: legacy, ..RunOptions::default() }, rate));
        }
        counts_by.push(per_v);
        sort_by.push(sort_v);
        frames_by.push(frames_v);
        byte_by.push(byte_v);
        oc_by.push(oc_v);
        mom_by.push(mom_v);
    }
    let pooled = |seqs: &[usize], c: usize| {
        let all: Vec<&Counts> = seqs.iter().flat_map(|&s| counts_by[s].iter().map(move |v| &v[c])).collect();
        Metrics::from_counts(&Counts::merge(all)).idf1
    };
    // the protocol chooses among the second run's 16 candidates (the first 16: confirmation
    // 1/3 s, no re-update); the third run's 64 are the extended grid, reported beside it
    let best_of = |seqs: &[usize], n: usize| {
        // ties go to the earlier candidate
        (0..n).fold(0, |b, c| if pooled(seqs, c) > pooled(seqs, b) + 1e-12 { c } else { b })
    };
    let best = |seqs: &[usize]| best_of(seqs, PROTOCOL_GRID);
    println!("| held out | chosen on the other three | variant | ViBe IDF1 | SORT IDF1 | ViBe, lifetimes in frames (session 4) IDF1 | ByteTrack IDF1 | ViBe ID sw. | SORT ID sw. |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let (mut held_vibe, mut held_sort, mut held_frames, mut held_byte) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut worst_gap = f64::INFINITY;
    for s in 0..SEQUENCES.len() {
        let others: Vec<usize> = (0..SEQUENCES.len()).filter(|&o| o != s).collect();
        let c = best(&others);
        for v in 0..VARIANTS.len() {
            let (m, sm, fm, bm) = (
                Metrics::from_counts(&counts_by[s][v][c]),
                Metrics::from_counts(&sort_by[s][v]),
                Metrics::from_counts(&frames_by[s][v]),
                Metrics::from_counts(&byte_by[s][v]),
            );
            worst_gap = worst_gap.min(100.0 * (m.idf1 - sm.idf1));
            println!(
                "| {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} |",
                SEQUENCES[s].0,
                cands[c].0,
                VARIANTS[v],
                100.0 * m.idf1,
                100.0 * sm.idf1,
                100.0 * fm.idf1,
                100.0 * bm.idf1,
                m.num_switches,
                sm.num_switches
            );
            held_vibe.push(counts_by[s][v][c].clone());
            held_sort.push(sort_by[s][v].clone());
            held_frames.push(frames_by[s][v].clone());
            held_byte.push(byte_by[s][v].clone());
        }
    }
    let total = |c: &[Counts]| 100.0 * Metrics::from_counts(&Counts::merge(c)).idf1;
    let (v, so, fr, by) = (total(&held_vibe), total(&held_sort), total(&held_frames), total(&held_byte));
    println!("| all held-out | | every variant | {v:.1} | {so:.1} | {fr:.1} | {by:.1} | | |");
    for (v, name) in VARIANTS.iter().enumerate() {
        let pick = |all: &[Counts]| all.iter().skip(v).step_by(VARIANTS.len()).cloned().collect::<Vec<_>>();
        println!(
            "| all held-out | | {} | {:.1} | {:.1} | {:.1} | {:.1} | | |",
            name,
            total(&pick(&held_vibe)),
            total(&pick(&held_sort)),
            total(&pick(&held_frames)),
            total(&pick(&held_byte))
        );
    }
    // the extended grid's selection, held out the same way: does choosing among more
    // candidates generalise better?
    println!("\nThe same protocol over the extended grid ({} candidates):", cands.len());
    println!("| held out | chosen on the other three | {} | all variants |", VARIANTS.join(" | "));
    println!("|---|---|{}---|", "---|".repeat(VARIANTS.len()));
    let mut held_ext = Vec::new();
    for s in 0..SEQUENCES.len() {
        let others: Vec<usize> = (0..SEQUENCES.len()).filter(|&o| o != s).collect();
        let c = best_of(&others, cands.len());
        let cells: Vec<String> = (0..VARIANTS.len())
            .map(|v| format!("{:.1}", 100.0 * Metrics::from_counts(&counts_by[s][v][c]).idf1))
            .collect();
        held_ext.extend(counts_by[s].iter().map(|v| v[c].clone()));
        println!(
            "| {} | {} | {} | {:.1} |",
            SEQUENCES[s].0,
            cands[c].0,
            cells.join(" | "),
            total(&counts_by[s].iter().map(|v| v[c].clone()).collect::<Vec<_>>())
        );
    }
    println!("| all held-out | | | | | {:.1} (the protocol's grid: {v:.1}) |", total(&held_ext));
    println!("\nPooled IDF1 of every candidate on all four sequences (the choice: all variants; then each variant):");
    println!("| candidate | all variants | {} |", VARIANTS.join(" | "));
    println!("|---|---|{}", "---|".repeat(VARIANTS.len()));
    let all: Vec<usize> = (0..SEQUENCES.len()).collect();
    let per_variant = |pick: &dyn Fn(usize, usize) -> Counts| {
        (0..VARIANTS.len())
            .map(|v| {
                let c: Vec<Counts> = (0..SEQUENCES.len()).map(|s| pick(s, v)).collect();
                format!("{:.1}", 100.0 * Metrics::from_counts(&Counts::merge(&c)).idf1)
            })
            .collect::<Vec<_>>()
            .join(" | ")
    };
    for (c, (name, _)) in cands.iter().enumerate() {
        println!("| {name} | {:.1} | {} |", 100.0 * pooled(&all, c), per_variant(&|s, v| counts_by[s][v][c].clone()));
    }
    let every = |by: &Vec<Vec<Counts>>| {
        let c: Vec<&Counts> = by.iter().flatten().collect();
        100.0 * Metrics::from_counts(&Counts::merge(c)).idf1
    };
    println!(
        "| ViBe, lifetimes in frames (session 4) | {:.1} | {} |",
        every(&frames_by),
        per_variant(&|s, v| frames_by[s][v].clone())
    );
    println!("| SORT | {:.1} | {} |", every(&sort_by), per_variant(&|s, v| sort_by[s][v].clone()));
    println!("| ByteTrack | {:.1} | {} |", every(&byte_by), per_variant(&|s, v| byte_by[s][v].clone()));
    println!("| OC-SORT | {:.1} | {} |", every(&oc_by), per_variant(&|s, v| oc_by[s][v].clone()));
    println!(
        "| ViBe defaults + OC-SORT's momentum 0.2 (ablation, not in the grid) | {:.1} | {} |",
        every(&mom_by),
        per_variant(&|s, v| mom_by[s][v].clone())
    );
    println!("worst held-out gap to SORT: {worst_gap:+.1} IDF1 points");
    let chosen = cands[best(&all)].1;
    let d = ViBeConfig::default();
    assert!(
        chosen.max_lost_s == d.max_lost_s
            && chosen.nn_radius == d.nn_radius
            && chosen.low_score == d.low_score
            && chosen.confirm_s == d.confirm_s
            && chosen.reupdate == d.reupdate,
        "chosen on all four sequences: {} — the default (max_lost_s {}, nn_radius {}, low_score {}, confirm_s {}, reupdate {}) is not the protocol's choice",
        cands[best(&all)].0,
        d.max_lost_s,
        d.nn_radius,
        d.low_score,
        d.confirm_s,
        d.reupdate
    );
    assert!(v > so, "held-out ViBe IDF1 {v:.1} is not above SORT's {so:.1}");
}

/// Camera-motion compensation, measured with the moving-camera variant's own motion (a perfect
/// global-motion estimate: what the tracker's part of compensation is worth, apart from how well
/// OpenCV estimates the motion from pixels): ViBe (defaults) without and with it, per sequence,
/// beside SORT and ByteTrack (which, as published, do not compensate). With it, ViBe on the moving
/// variant must come back to within 1 IDF1 point of ViBe on the static sequence overall.
#[test]
fn camera_motion_compensation_on_the_moving_variant() {
    use vibe_edge::track::run::track_detections_moving;
    use vibe_edge::track::variants::{extent_centre, CameraMotion, CameraPath};
    use vibe_edge::track::ImageSpace;
    let Some(data) = require("data/mot15/train", "camera_motion_compensation_on_the_moving_variant") else { return };
    println!("| sequence | ViBe static | ViBe moving | ViBe moving, compensated | SORT moving | ByteTrack moving | OC-SORT moving |");
    println!("|---|---|---|---|---|---|---|");
    let (mut stat, mut plain, mut comp, mut sort, mut byte, mut oc) = (vec![], vec![], vec![], vec![], vec![], vec![]);
    for &(seq, .., fps) in &SEQUENCES {
        let (det, gt) = load(&data, seq);
        let frames = gt.iter().chain(&det).map(|r| r.frame).max().unwrap_or(0);
        let path = CameraPath::new(&CameraMotion::default(), fps, frames, extent_centre(&gt));
        let (d, g) = (path.apply_rows(&det), path.apply_rows(&gt));
        let vibe =
            RunOptions { vibe: ViBeConfig { frame_rate: fps, ..ViBeConfig::default() }, ..RunOptions::default() };
        let score = |tracks: Vec<vibe_shared::Track>, gt: &[MotRow]| {
            let hyp: Vec<MotRow> = tracks.iter().map(MotRow::from_track).collect();
            evaluate(&IouMatcher::MOTCHALLENGE, &boxes(gt, Some(1.0)), &boxes(&hyp, None)).unwrap()
        };
        let moved = track_detections_moving(&detections_by_frame(&d), &vibe, ImageSpace, &path.motions(), |_, _| {});
        let c = [
            counts(&det, &gt, &vibe, fps),
            counts(&d, &g, &vibe, fps),
            score(moved, &g),
            counts(&d, &g, &RunOptions { kind: TrackerKind::Sort, ..vibe }, fps),
            counts(&d, &g, &RunOptions { kind: TrackerKind::ByteTrack, ..vibe }, fps),
            counts(&d, &g, &RunOptions { kind: TrackerKind::OcSort, ..vibe }, fps),
        ];
        let idf1: Vec<String> = c.iter().map(|c| format!("{:.1}", 100.0 * Metrics::from_counts(c).idf1)).collect();
        println!("| {seq} | {} |", idf1.join(" | "));
        for (all, c) in [&mut stat, &mut plain, &mut comp, &mut sort, &mut byte, &mut oc].into_iter().zip(c) {
            all.push(c);
        }
    }
    let total = |c: &[Counts]| 100.0 * Metrics::from_counts(&Counts::merge(c)).idf1;
    let t = [total(&stat), total(&plain), total(&comp), total(&sort), total(&byte), total(&oc)];
    println!("| OVERALL | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |", t[0], t[1], t[2], t[3], t[4], t[5]);
    assert!(t[2] > t[1], "compensation does not help: {:.1} vs {:.1}", t[2], t[1]);
    assert!(t[2] >= t[0] - 1.0, "compensated moving {:.1} is more than 1 point below static {:.1}", t[2], t[0]);
}
