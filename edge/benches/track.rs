//! Tracker-only speed: frames per second of the ViBe tracker and the SORT, ByteTrack and IOU baselines on the four
//! MOT15 detection files (when ../shared/data is there) and on synthetic crowds of 10, 100 and
//! 500 objects per frame. Detections are read and split by frame before timing; one iteration
//! tracks a whole sequence with a fresh tracker.
//!
//! `cargo bench -p vibe-edge --bench track` (criterion's throughput line is frames/s).

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use vibe_edge::track::bytetrack::{ByteTrackConfig, ByteTracker};
use vibe_edge::track::run::{detections_by_frame, split_by_frame, synthetic_crowd};
use vibe_edge::track::{
    FrameTracker, ImageSpace, IouConfig, IouTracker, SortConfig, SortTracker, ViBeConfig, ViBeTracker,
};
use vibe_shared::formats::mot::{read_mot, MotKind};
use vibe_shared::testdata::shared_dir;
use vibe_shared::Detection;

/// Track every frame with a fresh tracker; the rows reported, so nothing is optimised away.
fn track(tracker: &mut impl FrameTracker, frames: &[Vec<Detection>]) -> usize {
    frames.iter().enumerate().map(|(f, dets)| tracker.update(f as u32 + 1, dets).len()).sum()
}

fn bench_frames(c: &mut Criterion, group: &str, name: &str, frames: &[Vec<Detection>], capacity: usize) {
    let mut g = c.benchmark_group(group);
    g.throughput(Throughput::Elements(frames.len() as u64));
    g.bench_function(format!("vibe/{name}"), |b| {
        b.iter(|| {
            track(
                &mut ViBeTracker::new(ViBeConfig { capacity, ..ViBeConfig::default() }, ImageSpace),
                black_box(frames),
            )
        })
    });
    g.bench_function(format!("sort/{name}"), |b| {
        b.iter(|| track(&mut SortTracker::new(SortConfig { capacity, ..SortConfig::default() }), black_box(frames)))
    });
    g.bench_function(format!("bytetrack/{name}"), |b| {
        b.iter(|| {
            track(&mut ByteTracker::new(ByteTrackConfig { capacity, ..ByteTrackConfig::default() }), black_box(frames))
        })
    });
    g.bench_function(format!("iou/{name}"), |b| {
        b.iter(|| track(&mut IouTracker::new(IouConfig { capacity, ..IouConfig::default() }), black_box(frames)))
    });
    g.finish();
}

fn mot15(c: &mut Criterion) {
    let data = shared_dir().join("data/mot15/train");
    for seq in ["TUD-Campus", "TUD-Stadtmitte", "KITTI-17", "PETS09-S2L1"] {
        let Ok(rows) = read_mot(&data.join(seq).join("det/det.txt"), MotKind::Detections) else {
            eprintln!("skipped mot15/{seq}: {} not found", data.display());
            continue;
        };
        bench_frames(c, "mot15", seq, &split_by_frame(&detections_by_frame(&rows)), 64);
    }
}

fn crowds(c: &mut Criterion) {
    for (n, frames) in [(10, 200), (100, 100), (500, 20)] {
        bench_frames(c, "crowd", &format!("{n}_per_frame"), &synthetic_crowd(frames, n, 7), 2 * n);
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(2));
    targets = mot15, crowds
}
criterion_main!(benches);
