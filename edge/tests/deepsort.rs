//! The Deep SORT baseline (`vibe_edge::track::deepsort`) on real data and under the allocation
//! counter:
//! - on the four MOT15 sequences of `track_mot15.rs` (SORT's Faster R-CNN detections, scored
//!   with the project's metrics against MOT15 ground truth), next to our SORT: without features
//!   (the IOU-only fallback) and with *oracle* appearance features (each detection gets the
//!   embedding of the ground-truth person it overlaps most, IoU ≥ 0.5; a seeded random one
//!   otherwise), the best any appearance model could give the cascade. `-- --nocapture` prints
//!   the table;
//! - after warm-up an update allocates nothing, with and without features.
//!
//! Its own test binary, as `track_alloc.rs`: the counting allocator counts per thread.

use std::path::Path;

use vibe_edge::track::deepsort::{DeepSortConfig, DeepSortTracker};
use vibe_edge::track::run::{detections_by_frame, run_sequence, split_by_frame, synthetic_crowd};
use vibe_edge::track::{FrameTracker, ImageSpace, SortConfig, SortTracker, ViBeConfig, ViBeTracker};
use vibe_shared::formats::mot::{read_mot, MotKind, MotRow};
use vibe_shared::mot_metrics::{boxes, evaluate, Counts, IouMatcher, Metrics};
use vibe_shared::testdata::require;
use vibe_shared::{Detection, Track};

mod common;
use common::allocations_in;

const SEQUENCES: [&str; 4] = ["TUD-Campus", "TUD-Stadtmitte", "KITTI-17", "PETS09-S2L1"];

/// Length of the oracle embeddings.
const ORACLE_DIM: usize = 32;

/// A deterministic generator (the tests need no randomness crate); `seed` picks the stream.
struct Lcg(u64);
impl Lcg {
    fn unit_vector(seed: u64) -> Vec<f32> {
        let mut rng = Lcg(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(1));
        let v: Vec<f32> = (0..ORACLE_DIM).map(|_| rng.next() - 0.5).collect();
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        v.into_iter().map(|x| x / n).collect()
    }
    fn next(&mut self) -> f32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// Oracle features for `dets` (one frame, against that frame's ground truth `gt`): the ground-truth identity with the highest IoU
/// (≥ 0.5), as a fixed random unit vector per identity; detections that overlap nobody get a
/// vector of their own (seeded by frame and index).
fn oracle_features(dets: &[Detection], gt: &[&MotRow]) -> Vec<f32> {
    let mut out = Vec::with_capacity(dets.len() * ORACLE_DIM);
    for (i, d) in dets.iter().enumerate() {
        let best = gt
            .iter()
            .map(|g| (d.bbox.iou(&g.bbox), g.id))
            .filter(|&(iou, _)| iou >= 0.5)
            .max_by(|a, b| a.0.total_cmp(&b.0));
        let seed = match best {
            Some((_, id)) => id as u64,
            None => (1 << 40) + (u64::from(d.frame) << 16) + i as u64,
        };
        out.extend(Lcg::unit_vector(seed));
    }
    out
}

/// Feed `frames` (frame f is element f − 1) through `update(frame, detections, features, rows)`,
/// which appends the reported rows, with each frame's features or, without them, an empty slice
/// (which both trackers read as "no features", the same as `FrameTracker::update`).
fn run(
    frames: &[Vec<Detection>],
    features: Option<&[Vec<f32>]>,
    mut update: impl FnMut(u32, &[Detection], &[f32], &mut Vec<Track>),
) -> Vec<Track> {
    let mut rows = Vec::new();
    for (i, dets) in frames.iter().enumerate() {
        let f = features.map_or(&[][..], |fs| &fs[i][..]);
        update(i as u32 + 1, dets, f, &mut rows);
    }
    rows
}

fn run_deepsort(config: DeepSortConfig, frames: &[Vec<Detection>], features: Option<&[Vec<f32>]>) -> Vec<Track> {
    let mut t = DeepSortTracker::new(config);
    run(frames, features, |f, d, x, rows| rows.extend_from_slice(t.update_with_features(f, d, x)))
}

/// The ViBe tracker in image space (its defaults backfill).
fn run_vibe(config: ViBeConfig, frames: &[Vec<Detection>], features: Option<&[Vec<f32>]>) -> Vec<Track> {
    let mut t = ViBeTracker::new(config, ImageSpace);
    run(frames, features, |f, d, x, rows| rows.extend_from_slice(t.update_with_features(f, d, x)))
}

fn score(tracks: &[Track], gt: &[MotRow]) -> Counts {
    let hyp: Vec<MotRow> = tracks.iter().map(MotRow::from_track).collect();
    evaluate(&IouMatcher::MOTCHALLENGE, &boxes(gt, Some(1.0)), &boxes(&hyp, None)).unwrap()
}

/// Per tracker (in `names` order): metrics per sequence, then overall.
fn table(data: &Path) -> (Vec<&'static str>, Vec<Vec<Metrics>>) {
    let names = vec![
        "SORT (ours)",
        "Deep SORT, no features",
        "Deep SORT, no features, backfill",
        "Deep SORT, oracle features",
        "Deep SORT, oracle features, backfill",
        "ViBe (ours), no features",
        "ViBe (ours), oracle features",
    ];
    let mut counts: Vec<Vec<Counts>> = vec![Vec::new(); names.len()];
    for seq in SEQUENCES {
        let dir = data.join(seq);
        let dets = detections_by_frame(&read_mot(&dir.join("det/det.txt"), MotKind::Detections).unwrap());
        let gt = read_mot(&dir.join("gt/gt.txt"), MotKind::Tracks).unwrap();
        let frames = split_by_frame(&dets);
        let mut gt_by_frame: Vec<Vec<&MotRow>> = vec![Vec::new(); frames.len()];
        for g in &gt {
            if let Some(v) = (g.frame as usize).checked_sub(1).and_then(|i| gt_by_frame.get_mut(i)) {
                v.push(g);
            }
        }
        let features: Vec<Vec<f32>> = frames.iter().zip(&gt_by_frame).map(|(d, g)| oracle_features(d, g)).collect();
        let plain = DeepSortConfig::default();
        let backfill = DeepSortConfig { backfill: true, ..plain };
        let oracle = DeepSortConfig { feature_dim: ORACLE_DIM, ..plain };
        let oracle_backfill = DeepSortConfig { backfill: true, ..oracle };
        let runs = [
            run_sequence(&mut SortTracker::new(SortConfig::default()), &dets, |_, _| {}),
            run_deepsort(plain, &frames, None),
            run_deepsort(backfill, &frames, None),
            run_deepsort(oracle, &frames, Some(&features)),
            run_deepsort(oracle_backfill, &frames, Some(&features)),
            run_vibe(ViBeConfig::default(), &frames, None),
            run_vibe(ViBeConfig { feature_dim: ORACLE_DIM, ..ViBeConfig::default() }, &frames, Some(&features)),
        ];
        for (c, tracks) in counts.iter_mut().zip(&runs) {
            c.push(score(tracks, &gt));
        }
    }
    let metrics =
        counts.iter().map(|c| c.iter().chain([&Counts::merge(c)]).map(Metrics::from_counts).collect()).collect();
    (names, metrics)
}

#[test]
fn deepsort_on_mot15_next_to_sort() {
    let Some(data) = require("data/mot15/train", "deepsort_on_mot15_next_to_sort") else { return };
    let (names, metrics) = table(&data);
    println!("| tracker | sequence | IDF1 | IDP | IDR | MOTA | ID sw. | FP | FN | NT |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (name, ms) in names.iter().zip(&metrics) {
        for (seq, m) in SEQUENCES.iter().chain(&["OVERALL"]).zip(ms) {
            println!(
                "| {name} | {seq} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {} | {} |",
                100.0 * m.idf1,
                100.0 * m.idp,
                100.0 * m.idr,
                100.0 * m.mota,
                m.num_switches,
                m.num_false_positives,
                m.num_misses,
                m.num_unique_tracks
            );
        }
    }
    let overall = |k: usize| &metrics[k][SEQUENCES.len()];
    let (sort, plain, oracle) = (overall(0), overall(1), overall(3));
    // bounds a few points under what was measured (overall, 2026-12: Deep SORT without features
    // MOTA 60.6, IDF1 44.7, 150 ID switches; with oracle features IDF1 69.7, 53 switches): the
    // IOU-only fallback tracks about as well as SORT (MOTA 63.5, IDF1 46.3), and the cascade
    // given perfect appearance must more than halve the switches and lift IDF1 well above it
    let pct = |x: f64| 100.0 * x;
    assert!(pct(plain.mota) > 57.0, "no-feature MOTA {:.1} (SORT {:.1})", pct(plain.mota), pct(sort.mota));
    assert!(pct(plain.idf1) > 41.0, "no-feature IDF1 {:.1} (SORT {:.1})", pct(plain.idf1), pct(sort.idf1));
    assert!(pct(oracle.idf1) > 65.0, "oracle IDF1 {:.1}", pct(oracle.idf1));
    assert!(
        2 * oracle.num_switches < plain.num_switches,
        "oracle {} vs no-feature {} ID switches",
        oracle.num_switches,
        plain.num_switches
    );
}

#[test]
fn no_allocation_per_frame_after_warm_up() {
    let frames = synthetic_crowd(400, 40, 12345);
    assert!(allocations_in(|| drop(vec![1u8; 8])) >= 1, "the counting allocator counts");
    let mut plain = DeepSortTracker::new(DeepSortConfig::default());
    for (f, dets) in frames.iter().enumerate().take(100) {
        plain.update(f as u32 + 1, dets);
    }
    let n = allocations_in(|| {
        for (f, dets) in frames.iter().enumerate().skip(100) {
            plain.update(f as u32 + 1, dets);
        }
    });
    assert_eq!(n, 0, "deepsort: {n} allocations in 300 frames of a 40-object crowd after warm-up");

    let config = DeepSortConfig { feature_dim: 16, feature_budget: 10, ..DeepSortConfig::default() };
    let mut featured = DeepSortTracker::new(config);
    let features: Vec<Vec<f32>> =
        frames.iter().map(|d| (0..d.len() * 16).map(|i| ((i % 16) as f32 + 1.0).recip()).collect()).collect();
    for (f, dets) in frames.iter().enumerate().take(100) {
        featured.update_with_features(f as u32 + 1, dets, &features[f]);
    }
    let before = featured.match_counts()[0];
    let n = allocations_in(|| {
        for (f, dets) in frames.iter().enumerate().skip(100) {
            featured.update_with_features(f as u32 + 1, dets, &features[f]);
        }
    });
    assert_eq!(n, 0, "deepsort with features: {n} allocations after warm-up");
    assert!(featured.match_counts()[0] > before, "the cascade ran: {:?}", featured.match_counts());

    let Some(det) = require("data/mot15/train/PETS09-S2L1/det/det.txt", "no_allocation_per_frame_after_warm_up") else {
        return;
    };
    let frames = split_by_frame(&detections_by_frame(&read_mot(Path::new(&det), MotKind::Detections).unwrap()));
    let mut t = DeepSortTracker::new(DeepSortConfig { backfill: true, ..DeepSortConfig::default() });
    for (f, dets) in frames.iter().enumerate().take(50) {
        t.update(f as u32 + 1, dets);
    }
    let n = allocations_in(|| {
        for (f, dets) in frames.iter().enumerate().skip(50) {
            t.update(f as u32 + 1, dets);
        }
    });
    assert_eq!(n, 0, "deepsort: {n} allocations on PETS09-S2L1 after 50 frames");
}
