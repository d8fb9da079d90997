//! After warm-up, preprocessing and decoding + NMS allocate nothing per frame (Rust heap); the
//! whole `detect` call's count — ort's `run` and its outputs — is measured and printed. Its own
//! test binary, so no other test shares the counting allocator.

use opencv::core::Mat;
use vibe_edge::detect::decode::{decode_yolox, nms};
use vibe_edge::detect::preprocess::Preprocessor;
use vibe_edge::detect::{Detector, DetectorConfig, ModelKind, ScoreThresholds};
use vibe_edge::source::VideoSource;

mod common;
use common::allocations_in;

#[test]
fn the_per_frame_stages_allocate_nothing_after_warm_up() {
    let test = "the_per_frame_stages_allocate_nothing_after_warm_up";
    let (Some(video), Some(model)) = (
        vibe_shared::testdata::require("data/video/traffic_overhead_640x360.mp4", test),
        vibe_shared::testdata::require("models/yolox_nano.onnx", test),
    ) else {
        return;
    };
    let mut source = VideoSource::open(&video).unwrap();
    let mut frames: Vec<Mat> = Vec::new();
    for _ in 0..12 {
        let mut f = Mat::default();
        source.read_into(&mut f).unwrap().unwrap();
        frames.push(f);
    }
    let config = DetectorConfig { model: Some(model), ..DetectorConfig::default() };
    let mut detector = Detector::new(&config).unwrap();
    let mut pre = Preprocessor::new(ModelKind::Yolox.input_spec());
    // One real YOLOX output per frame, to decode again under the counter.
    let mut outputs = Vec::new();
    let mut session = vibe_edge::runtime::session_from_file(detector.model_path(), 1).unwrap();
    for f in &frames {
        pre.run(f).unwrap();
        let (shape, values) = vibe_edge::runtime::run_single_f32(&mut session, &pre.shape(), pre.tensor()).unwrap();
        outputs.push((shape, values, pre.run(f).unwrap()));
        detector.detect(f).unwrap(); // warm-up of the detector's own buffers
    }
    let th = ScoreThresholds::default();
    let mut boxes = Vec::with_capacity(256);
    let (mut pre_allocs, mut post_allocs, mut detect_allocs) = (0, 0, 0);
    for (f, (shape, values, map)) in frames.iter().zip(&outputs) {
        pre_allocs += allocations_in(|| {
            pre.run(f).unwrap();
        });
        post_allocs += allocations_in(|| {
            decode_yolox(values, shape, 416, map, &th, &mut boxes).unwrap();
            nms(&mut boxes, 0.45);
        });
        detect_allocs += allocations_in(|| {
            detector.detect(f).unwrap();
        });
    }
    eprintln!(
        "Rust heap allocations over {} frames: preprocess {pre_allocs}, decode+NMS {post_allocs}, whole detect {detect_allocs} ({:.1} per frame, ort's run and outputs)",
        frames.len(),
        detect_allocs as f64 / frames.len() as f64
    );
    assert_eq!(pre_allocs, 0, "preprocessing allocates");
    assert_eq!(post_allocs, 0, "decoding + NMS allocates");
}
