//! After warm-up the trackers allocate nothing per frame: a counting global allocator watches
//! every `update` after the first frames of a synthetic crowd (and of PETS09-S2L1 when the
//! reference data is there). Its own test binary, so no other test shares the allocator.

use std::path::Path;

use vibe_edge::track::run::{detections_by_frame, split_by_frame, synthetic_crowd};
use vibe_edge::track::{
    FrameTracker, ImageSpace, IouConfig, IouTracker, SortConfig, SortTracker, ViBeConfig, ViBeTracker,
};
use vibe_shared::formats::mot::{read_mot, MotKind};
use vibe_shared::testdata::require;
use vibe_shared::Detection;

mod common;
use common::allocations_in;

/// Allocations per tracker over `frames[warm_up..]`, after feeding `frames[..warm_up]`.
fn after_warm_up(frames: &[Vec<Detection>], warm_up: usize) -> Vec<(&'static str, usize)> {
    let mut vibe = ViBeTracker::new(ViBeConfig::default(), ImageSpace);
    let mut sort = SortTracker::new(SortConfig::default());
    let mut iou = IouTracker::new(IouConfig::default());
    let trackers: [(&'static str, &mut dyn FrameTracker); 3] =
        [("vibe", &mut vibe), ("sort", &mut sort), ("iou", &mut iou)];
    let mut counts = Vec::new();
    for (name, tracker) in trackers {
        for (f, dets) in frames[..warm_up].iter().enumerate() {
            tracker.update(f as u32 + 1, dets);
        }
        let n = allocations_in(|| {
            for (f, dets) in frames.iter().enumerate().skip(warm_up) {
                tracker.update(f as u32 + 1, dets);
            }
        });
        counts.push((name, n));
    }
    counts
}

#[test]
fn no_allocation_per_frame_after_warm_up() {
    // the allocator sees this test's allocations: it is the only thread counting
    let frames = synthetic_crowd(400, 40, 12345);
    assert!(allocations_in(|| drop(vec![1u8; 8])) >= 1, "the counting allocator counts");
    for (name, n) in after_warm_up(&frames, 100) {
        assert_eq!(n, 0, "{name}: {n} allocations in 300 frames of a 40-object crowd after warm-up");
    }

    // with appearance features: stage 1 and the feature gallery too
    let mut vibe =
        ViBeTracker::new(ViBeConfig { feature_dim: 16, feature_budget: 10, ..ViBeConfig::default() }, ImageSpace);
    let features: Vec<Vec<f32>> =
        frames.iter().map(|d| (0..d.len() * 16).map(|i| ((i % 16) as f32 + 1.0).recip()).collect()).collect();
    for (f, dets) in frames.iter().enumerate().take(100) {
        vibe.update_with_features(f as u32 + 1, dets, &features[f]);
    }
    let n = allocations_in(|| {
        for (f, dets) in frames.iter().enumerate().skip(100) {
            vibe.update_with_features(f as u32 + 1, dets, &features[f]);
        }
    });
    assert_eq!(n, 0, "vibe with features: {n} allocations after warm-up");
    assert!(vibe.stage_counts()[0] > 0, "stage 1 ran: {:?}", vibe.stage_counts());

    // real data: PETS09-S2L1's detections
    let Some(det) = require("data/mot15/train/PETS09-S2L1/det/det.txt", "no_allocation_per_frame_after_warm_up") else {
        return;
    };
    let dets = detections_by_frame(&read_mot(Path::new(&det), MotKind::Detections).unwrap());
    for (name, n) in after_warm_up(&split_by_frame(&dets), 50) {
        assert_eq!(n, 0, "{name}: {n} allocations on PETS09-S2L1 after 50 frames");
    }
}
