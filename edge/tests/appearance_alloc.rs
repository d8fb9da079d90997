//! After warm-up, cutting crops allocates nothing on the Rust heap; the whole `embed` call's
//! count (ort's `run` and its outputs) is measured and printed. Its own test binary, so no other
//! test shares the counting allocator.

use opencv::core::{Mat, Scalar, CV_8UC3};
use vibe_edge::appearance::{test_model, CropCutter, Embedder};
use vibe_shared::formats::crops::CropFamily;
use vibe_shared::{BBox, Detection, RoadUserClass};

mod common;
use common::allocations_in;

#[test]
fn cutting_allocates_nothing_after_warm_up() {
    let frame = Mat::new_rows_cols_with_default(480, 640, CV_8UC3, Scalar::new(10.0, 200.0, 30.0, 0.0)).unwrap();
    let boxes: Vec<(BBox, CropFamily)> = (0..30)
        .map(|i| {
            let x = -20.0 + 21.0 * f64::from(i);
            let family = if i % 3 == 0 { CropFamily::Vehicle } else { CropFamily::Person };
            (BBox::new(x, 10.0 + 9.0 * f64::from(i), 20.0 + f64::from(i), 50.0 + 2.0 * f64::from(i)), family)
        })
        .collect();
    let mut cutter = CropCutter::new().unwrap();
    let mut out = vec![0u8; CropFamily::Person.crop_bytes()];
    for (b, f) in &boxes {
        cutter.cut(&frame, b, *f, &mut out[..f.crop_bytes()]).unwrap();
    }
    let n = allocations_in(|| {
        for (b, f) in &boxes {
            cutter.cut(&frame, b, *f, &mut out[..f.crop_bytes()]).unwrap();
        }
    });
    assert_eq!(n, 0, "{n} Rust heap allocations cutting 30 crops after warm-up");

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("person.onnx");
    let weights: Vec<f32> = (0..3 * 16).map(|i| (i as f32 * 0.3).cos()).collect();
    std::fs::write(&path, test_model(CropFamily::Person, 16, &weights).unwrap()).unwrap();
    let mut embedder = Embedder::load(&path, 1, 64).unwrap();
    let dets: Vec<Detection> = boxes
        .iter()
        .map(|(b, _)| Detection {
            frame: 1,
            bbox: *b,
            score: 0.9,
            class: Some(RoadUserClass::Pedestrian),
            ground: None,
        })
        .collect();
    embedder.embed(&frame, &dets).unwrap();
    let n = allocations_in(|| {
        embedder.embed(&frame, &dets).unwrap();
    });
    eprintln!("Rust heap allocations of one embed call of 30 detections after warm-up: {n} (ort's run and outputs)");
}
