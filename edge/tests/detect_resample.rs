//! Cost of FastestDet's pixel-area resampling against bilinear, measured interleaved on real
//! frames (a measurement, run on demand):
//! `cargo test --release -p vibe-edge --test detect_resample -- --ignored --nocapture`.

use std::time::Instant;

use opencv::core::{Mat, Size};
use vibe_edge::detect::preprocess::{Fit, InputSpec, Preprocessor, Resample};
use vibe_edge::detect::ModelKind;
use vibe_edge::source::{FrameSource, VideoSource};

#[test]
#[ignore = "a timing measurement; run with --ignored --nocapture"]
fn area_against_bilinear_resampling() {
    let test = "area_against_bilinear_resampling";
    let Some(video) = vibe_shared::testdata::require("data/video/traffic_overhead_640x360.mp4", test) else {
        return;
    };
    let linear = ModelKind::FastestDet.input_spec();
    assert_eq!(linear.resample, Resample::Linear);
    let area = InputSpec { resample: Resample::Area, ..linear };
    assert!(matches!(linear.fit, Fit::Stretch));
    for size in [None, Some((1280, 720))] {
        let mut source = VideoSource::open(&video).unwrap();
        let (mut pa, mut pl) = (Preprocessor::new(area), Preprocessor::new(linear));
        let (mut frame, mut big) = (Mat::default(), Mat::default());
        let (mut ta, mut tl) = (Vec::new(), Vec::new());
        let mut n = 0;
        while n < 200 && source.next_frame(&mut frame).unwrap().is_some() {
            let f = match size {
                Some((w, h)) => {
                    opencv::imgproc::resize(&frame, &mut big, Size::new(w, h), 0.0, 0.0, opencv::imgproc::INTER_LINEAR)
                        .unwrap();
                    &big
                }
                None => &frame,
            };
            let order: [bool; 2] = if n % 2 == 0 { [true, false] } else { [false, true] };
            for use_area in order {
                let t = Instant::now();
                if use_area {
                    pa.run(f).unwrap();
                    ta.push(t.elapsed().as_secs_f64() * 1e3);
                } else {
                    pl.run(f).unwrap();
                    tl.push(t.elapsed().as_secs_f64() * 1e3);
                }
            }
            n += 1;
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_unstable_by(f64::total_cmp);
            v[v.len() / 2]
        };
        eprintln!(
            "{:?}: preprocess median over {n} frames: area {:.3} ms, bilinear {:.3} ms",
            size.unwrap_or((640, 360)),
            median(&mut ta),
            median(&mut tl)
        );
    }
}
