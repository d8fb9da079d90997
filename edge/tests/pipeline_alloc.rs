//! Rust heap allocations of the stage loops after warm-up (Rust heap only: ONNX Runtime's and
//! OpenCV's C++ allocations are not visible to the Rust allocator at all).
//!
//! - The per-item work of our code allocates nothing: the exporter's `push` (rows, detection
//!   rows, held headings) and its commits (fsync and journal record), the metrics every stage
//!   updates per item, the detector stage's ground points, the tracker stage's stepping over
//!   frames it never saw.
//! - The real stage loops on real footage: the four stages as threads over 150 frames of
//!   vtest.avi, every item of the detector, tracker and exporter loops (receive → publish)
//!   counted through the stages' item probe after 30 items of warm-up. Measured (2026-12-12):
//!   detector 5 per frame = 3 inside ort's `run` (its output values; see detect_alloc.rs) + one
//!   per iceoryx2 publish (the batch and the progress message); tracker 1 and exporter 1 = their
//!   one iceoryx2 publish each. iceoryx2 0.10 allocates once per `send` on the Rust heap (measured
//!   here on a scratch service; receiving allocates nothing). The test asserts exactly that: no
//!   item allocates beyond those. The exporter's end of stream (completing the hour's files)
//!   allocates about 20 times, once a stream.
//! - The same with `[appearance]` (a person test model of 128 floats): the detector's item adds
//!   one `Embedder::embed` = one ort `run` per family with detections (vtest.avi: the person
//!   family only), whose Rust-side input list and output values allocate like the detector's
//!   (measured on the same frames and asserted as the bound). Measured (2026-12-12): detector 9
//!   per frame = 3 (detect) + 4 (embed: the `ort::inputs!` list and the run's outputs) + 2
//!   sends; tracker and exporter 1 each, as without appearance. The crops, the batch buffers and the embedding
//!   copy into the shared-memory batch allocate nothing. The tracker's item with embeddings
//!   (`update_with_features` over the batch's block, read in place) still allocates only its
//!   one send.
//!
//! Its own test binary, so no other test shares the counting allocator.

use std::time::Duration;

use vibe_edge::export::{ExportOptions, Exporter};
use vibe_edge::pipeline::stages::{ground_point, step_over_gap};
use vibe_edge::telemetry::{Metrics, StageState};
use vibe_edge::track::{FrameTracker, ImageSpace, ViBeConfig, ViBeTracker};
use vibe_edge::wire::{BatchHeader, DetectionBatch, DetectionMsg, TrackBatch, TrackMsg};
use vibe_shared::{BBox, Detection, RoadUserClass};

use std::sync::atomic::AtomicBool;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use vibe_edge::pipeline::stages::{run_stage, ItemProbe, Stage, StageContext};

#[path = "common/run.rs"]
#[allow(dead_code)]
mod run_common;
use run_common::CAMERA;

mod common;

/// The counting allocator counts on a thread inside `allocations_in`, but into one global
/// counter: two threads counting at the same time would see each other's allocations. Every
/// count of this binary (its tests run in parallel, and the stage threads) holds this lock.
static COUNTING: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Allocations of `f` on this thread, counted alone.
fn allocations_in(f: impl FnOnce()) -> usize {
    let _alone = COUNTING.lock().unwrap_or_else(|p| p.into_inner());
    common::allocations_in(f)
}

const STREAM: u64 = 0xa110c;

/// Frame `f`: 40 tracks walking, and their 40 detections.
fn frame(f: u64) -> (TrackBatch, DetectionBatch) {
    let ts = f * 66_000_000;
    let mut tracks = TrackBatch {
        header: BatchHeader { frame: f, timestamp_ns: ts, stream: STREAM, ..Default::default() },
        ..Default::default()
    };
    let mut dets = DetectionBatch::default();
    dets.clear(BatchHeader { frame: f, timestamp_ns: ts, stream: STREAM, ..Default::default() });
    for k in 0..40u32 {
        let bbox = [f as f32 + 30.0 * k as f32, 100.0, 20.0, 50.0];
        let slow = f % 20 < 10; // half the time standing: the held heading is used
        tracks.push(TrackMsg {
            id: 1 + k,
            class: RoadUserClass::Pedestrian.code(),
            bbox,
            ground: [f as f32 * 0.1, k as f32],
            velocity: if slow { [0.05, 0.0] } else { [1.0, 0.5] },
            frame: f,
            timestamp_ns: ts,
            ..Default::default()
        });
        let b = BBox::new(f64::from(bbox[0]), 100.0, 20.0, 50.0);
        dets.push(DetectionMsg::new(b, 0.8, Some(RoadUserClass::Pedestrian)));
    }
    (tracks, dets)
}

#[test]
fn exporter_push_and_commit_allocate_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let options = ExportOptions {
        trajectories: true,
        mot: true,
        mot_detections: true,
        fsync_interval: Duration::from_secs(3600),
        budget: Default::default(),
    };
    let mut e = Exporter::open(dir.path(), options).unwrap();
    let frames: Vec<_> = (0..300).map(frame).collect();
    for (t, d) in &frames[..20] {
        e.push_with_detections(t, Some(d), 1).unwrap();
    }
    let n = allocations_in(|| {
        for (t, d) in &frames[20..280] {
            e.push_with_detections(t, Some(d), 1).unwrap();
        }
    });
    assert_eq!(n, 0, "{n} allocations in 260 frames of 40 rows + 40 detections");
    // a commit (the record is formatted into a reused buffer)
    let per_commit = allocations_in(|| e.commit().unwrap());
    assert_eq!(per_commit, 0, "{per_commit} allocations in one commit");
    for (t, d) in &frames[280..] {
        e.push_with_detections(t, Some(d), 1).unwrap();
    }
    e.finish().unwrap();
    assert_eq!(e.stats().detection_rows, 300 * 40);
}

#[test]
fn per_item_stage_work_allocates_nothing() {
    let m = Metrics::with_log_capacity(4096);
    m.set_stall_timeout(Duration::from_secs(30));
    let stage_time = Metrics::histogram(&m.stage_latency, "tracker");
    let dropped = Metrics::counter(&m.frames_dropped, "reason", "queue_full");
    for s in 0..4 {
        m.set_state(s, StageState::Running);
    }
    let camera = {
        let text = "[image]\nwidth = 768\nheight = 576\n[intrinsics]\nfx = 800.0\nfy = 800.0\ncx = 384.0\ncy = 288.0\n\
                    [pose]\nrotation = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]\ntranslation = [0.0, 0.0, 20.0]\n";
        let file = vibe_shared::formats::camera::parse_camera(text, std::path::Path::new("cam.toml")).unwrap();
        vibe_calib::Camera::from_file(&file)
    };
    let mut tracker = ViBeTracker::new(ViBeConfig::default(), ImageSpace);
    let dets = |f: u32| -> Vec<Detection> {
        (0..20)
            .map(|k| Detection {
                frame: f,
                bbox: BBox::new(f64::from(f) * 2.0 + 40.0 * f64::from(k), 200.0, 20.0, 50.0),
                score: 0.9,
                class: Some(RoadUserClass::Pedestrian),
                ground: None,
            })
            .collect()
    };
    let all: Vec<Vec<Detection>> = (1..=200).map(dets).collect();
    for f in 1..=50u32 {
        tracker.update(f, &all[f as usize - 1]);
    }
    let mut sink = 0.0f32;
    let n = allocations_in(|| {
        let mut last = 49u64; // 0-based frame of MOT frame 50
        for f in (51..=200u32).step_by(3) {
            // every third frame reaches the tracker: two dropped before it each time
            for stage in 0..4 {
                m.begin(stage);
                m.handed_on(stage);
            }
            step_over_gap(&mut tracker, last, u64::from(f - 1), 1.0, 31);
            last = u64::from(f - 1);
            tracker.update(f, &all[f as usize - 1]);
            for d in &all[f as usize - 1] {
                sink += ground_point(&camera, &d.bbox, d.class)[0];
            }
            stage_time.observe(0.001);
            m.latency_log[2].record(0.001);
            dropped.inc_by(2);
            m.tracker_gap_frames.inc_by(2);
            let _ = m.stalled(2);
        }
    });
    assert!(sink.is_finite());
    assert_eq!(n, 0, "{n} allocations in 50 tracker-stage items");
}

/// Items of each stage before counting starts.
const WARM_UP: usize = 30;

/// Per stage (as `Stage::ALL`): items seen, and the allocations of each item after
/// [`WARM_UP`], in order.
struct Tally {
    items: [AtomicUsize; 4],
    allocations: [std::sync::Mutex<Vec<usize>>; 4],
}

/// Runs the four stages as threads over `frames` frames of `video` with `extra` appended to the
/// configuration, counting every item's allocations after [`WARM_UP`]: per stage (as
/// `Stage::ALL`), the allocations of each counted item in order (the last is the end marker).
fn counted_run(
    tag: &str,
    video: &std::path::Path,
    model: &std::path::Path,
    frames: u64,
    extra: &str,
) -> Vec<Vec<usize>> {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("cam.toml"), CAMERA).unwrap();
    let text = format!(
        "[source]\nvideo = {:?}\nmax_frames = {frames}\n[detector]\nmodel = {:?}\n[tracker]\ncamera = \"cam.toml\"\n\
         [export]\ndir = \"out\"\nmot = true\nmot_detections = true\nfsync_interval_ms = 100\n[metrics]\nport = 0\n\
         [pipeline]\nservice_prefix = \"vibe/test/alloc-{tag}-{}\"\n{extra}",
        video.display().to_string(),
        model.display().to_string(),
        std::process::id()
    );
    let path = dir.path().join("edge.toml");
    std::fs::write(&path, text).unwrap();
    let config = Arc::new(vibe_edge::config::load(&path).unwrap());
    vibe_edge::pipeline::preflight(&config).unwrap();
    let tally = Arc::new(Tally { items: Default::default(), allocations: Default::default() });
    let theirs = Arc::clone(&tally);
    let probe: ItemProbe = Arc::new(move |stage: Stage, work: &mut dyn FnMut()| {
        let i = stage as usize;
        if theirs.items[i].fetch_add(1, Ordering::Relaxed) < WARM_UP {
            work();
        } else {
            let n = allocations_in(work);
            theirs.allocations[i].lock().unwrap().push(n);
        }
    });
    let metrics = Metrics::with_log_capacity(4096);
    let ctx = StageContext {
        config,
        realtime: false,
        metrics: Arc::clone(&metrics),
        stop: Arc::new(AtomicBool::new(false)),
        progress: indicatif::ProgressBar::hidden(),
        upstream_done: false,
        item_probe: Some(probe),
        ended_early: Default::default(),
    };
    // consumers first, as run_threads starts them
    let handles: Vec<_> = Stage::ALL
        .iter()
        .rev()
        .map(|&stage| {
            let ctx = ctx.clone();
            std::thread::spawn(move || run_stage(stage, &ctx))
        })
        .collect();
    for h in handles {
        h.join().unwrap().unwrap();
    }
    assert_eq!(metrics.frames_in.get(), frames);
    for stage in [Stage::Detector, Stage::Tracker, Stage::Exporter] {
        let c = tally.allocations[stage as usize].lock().unwrap().clone();
        let (end, steady) = c.split_last().expect("items were counted");
        let mut hist = std::collections::BTreeMap::new();
        for &n in steady {
            *hist.entry(n).or_insert(0usize) += 1;
        }
        eprintln!(
            "{tag}: {}: {} steady items, allocations per item {{count: items}} {hist:?}; end of stream {end}",
            stage.name(),
            steady.len()
        );
        assert!(steady.len() >= 100, "{} items", steady.len());
    }
    (0..4).map(|i| tally.allocations[i].lock().unwrap().clone()).collect()
}

#[test]
fn stage_loops_allocate_per_item_on_real_footage() {
    let test = "stage_loops_allocate_per_item_on_real_footage";
    let Some(video) = vibe_shared::testdata::require("data/video/vtest.avi", test) else { return };
    let Some(model) = vibe_shared::testdata::require("models/yolox_nano.onnx", test) else { return };
    let counts = counted_run("plain", &video, &model, 150, "");
    let send = iceoryx2_send_allocations();
    eprintln!("one iceoryx2 publish (send_copy of a u64, steady state): {send} allocation(s), inside iceoryx2");
    // The detector: ort's `run` (its Rust side: the output values) and two sends (the batch,
    // its progress), nothing else.
    let detect = detect_allocations(&video, &model);
    eprintln!("one Detector::detect on vtest.avi after warm-up: {detect:?} allocation(s), inside ort");
    let c = &counts[Stage::Detector as usize];
    let steady = &c[..c.len() - 1];
    let most = detect.iter().max().copied().unwrap_or(0);
    assert!(steady.iter().all(|&n| n <= most + 2 * send), "detector items beyond ort and two sends: {steady:?}");
    // The tracker publishes one batch an item, the exporter its progress: one iceoryx2 send
    // each, and nothing else.
    for stage in [Stage::Tracker, Stage::Exporter] {
        let c = &counts[stage as usize];
        let steady = &c[..c.len() - 1];
        assert!(steady.iter().all(|&n| n == send), "{}: items beyond the one send: {steady:?}", stage.name());
    }
}

/// With `[appearance]`: the detector stage also embeds every frame's detections (one ort run
/// for the person family; its output values are ort's Rust-side allocations, as the detector's),
/// and the tracker stage feeds the embeddings from shared memory to the tracker's appearance
/// stage. Nothing else allocates per item.
#[test]
fn stage_loops_with_appearance_allocate_only_inside_ort() {
    let test = "stage_loops_with_appearance_allocate_only_inside_ort";
    let Some(video) = vibe_shared::testdata::require("data/video/vtest.avi", test) else { return };
    let Some(model) = vibe_shared::testdata::require("models/yolox_nano.onnx", test) else { return };
    let dir = tempfile::tempdir().unwrap();
    let dim = vibe_edge::wire::MAX_EMBEDDING_DIM;
    let weights: Vec<f32> = (0..3 * dim).map(|i| ((i as f32 + 1.0) * 0.9).sin()).collect();
    let person = dir.path().join("person.onnx");
    let family = vibe_shared::formats::crops::CropFamily::Person;
    std::fs::write(&person, vibe_edge::appearance::test_model(family, dim, &weights).unwrap()).unwrap();
    let extra = format!("[appearance]\nmodel = {:?}\n", person.display().to_string());
    let counts = counted_run("appearance", &video, &model, 150, &extra);
    let send = iceoryx2_send_allocations();
    let detect = detect_allocations(&video, &model);
    let embed = embed_allocations(&video, &model, &person);
    eprintln!("one Embedder::embed of a frame's detections after warm-up: {embed:?} allocation(s), inside ort");
    let c = &counts[Stage::Detector as usize];
    let steady = &c[..c.len() - 1];
    let most = detect.iter().max().copied().unwrap_or(0) + embed.iter().max().copied().unwrap_or(0);
    assert!(
        steady.iter().all(|&n| n <= most + 2 * send),
        "detector items beyond ort's (detector {detect:?}, embedder {embed:?}) and two sends: {steady:?}"
    );
    for stage in [Stage::Tracker, Stage::Exporter] {
        let c = &counts[stage as usize];
        let steady = &c[..c.len() - 1];
        assert!(steady.iter().all(|&n| n == send), "{}: items beyond the one send: {steady:?}", stage.name());
    }
}

/// Allocations of `Embedder::embed` on the detections of five frames of `video`, after
/// warm-up.
fn embed_allocations(video: &std::path::Path, detector: &std::path::Path, person: &std::path::Path) -> Vec<usize> {
    let config = vibe_edge::detect::DetectorConfig {
        model: Some(detector.to_path_buf()),
        ..vibe_edge::detect::DetectorConfig::default()
    };
    let mut det = vibe_edge::detect::Detector::new(&config).unwrap();
    let mut embedder = vibe_edge::appearance::Embedder::load(person, 1, 256).unwrap();
    let mut source = vibe_edge::source::VideoSource::open(video).unwrap();
    let mut frames = Vec::new();
    for _ in 0..8 {
        let mut f = opencv::core::Mat::default();
        source.read_into(&mut f).unwrap().unwrap();
        let d: Vec<Detection> = det
            .detect(&f)
            .unwrap()
            .iter()
            .map(|b| Detection {
                frame: 1,
                bbox: b.bbox,
                score: f64::from(b.score),
                class: Some(b.class),
                ground: None,
            })
            .collect();
        assert!(!d.is_empty(), "vtest.avi has people in every early frame");
        frames.push((f, d));
    }
    for (f, d) in &frames[..3] {
        embedder.embed(f, d).unwrap();
    }
    frames[3..]
        .iter()
        .map(|(f, d)| {
            allocations_in(|| {
                embedder.embed(f, d).unwrap();
            })
        })
        .collect()
}

/// Allocations of `Detector::detect` on five frames of `video`, after warm-up.
fn detect_allocations(video: &std::path::Path, model: &std::path::Path) -> Vec<usize> {
    let config = vibe_edge::detect::DetectorConfig {
        model: Some(model.to_path_buf()),
        ..vibe_edge::detect::DetectorConfig::default()
    };
    let mut detector = vibe_edge::detect::Detector::new(&config).unwrap();
    let mut source = vibe_edge::source::VideoSource::open(video).unwrap();
    let mut frames = Vec::new();
    for _ in 0..8 {
        let mut f = opencv::core::Mat::default();
        source.read_into(&mut f).unwrap().unwrap();
        frames.push(f);
    }
    for f in &frames[..3] {
        detector.detect(f).unwrap();
    }
    frames[3..]
        .iter()
        .map(|f| {
            allocations_in(|| {
                detector.detect(f).unwrap();
            })
        })
        .collect()
}

/// Allocations of one steady-state iceoryx2 publish (measured on a scratch service).
fn iceoryx2_send_allocations() -> usize {
    use iceoryx2::prelude::*;
    let node = vibe_edge::pipeline::stages::node("alloc-probe").unwrap();
    let name = ServiceName::new(&format!("vibe/test/alloc-probe-{}", std::process::id())).unwrap();
    let service = node.service_builder(&name).publish_subscribe::<u64>().open_or_create().unwrap();
    let subscriber = service.subscriber_builder().create().unwrap();
    let publisher = service.publisher_builder().create().unwrap();
    for i in 0..10 {
        publisher.send_copy(i).unwrap();
        while subscriber.receive().unwrap().is_some() {}
    }
    let sends = allocations_in(|| {
        for i in 0..100 {
            publisher.send_copy(i).unwrap();
        }
    });
    let receives = allocations_in(|| while subscriber.receive().unwrap().is_some() {});
    assert_eq!(receives, 0, "a receive allocates");
    assert_eq!(sends % 100, 0, "{sends} allocations in 100 sends");
    sends / 100
}
