//! `vibe-edge detect` as a user meets it: MOTChallenge output, overlay video, one-line errors,
//! and a truncated video whose good frames are still written.

use std::path::{Path, PathBuf};
use std::process::Command;

use opencv::prelude::*;
use opencv::videoio;
use vibe_shared::formats::mot::{read_mot, MotKind};

fn vibe_edge() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vibe-edge"))
}

fn data(relative: &str, test: &str) -> Option<PathBuf> {
    vibe_shared::testdata::require(relative, test)
}

fn run(args: &[&str]) -> (Option<i32>, String) {
    let out = vibe_edge().args(args).output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn detect_writes_mot_rows_and_an_overlay() {
    let test = "detect_writes_mot_rows_and_an_overlay";
    let (Some(video), Some(model)) =
        (data("data/video/traffic_overhead_640x360.mp4", test), data("models/yolox_nano.onnx", test))
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (det, overlay) = (dir.path().join("det.txt"), dir.path().join("overlay.mp4"));
    let (code, err) = run(&[
        "detect",
        "--video",
        s(&video),
        "--model",
        s(&model),
        "--out",
        s(&det),
        "--overlay",
        s(&overlay),
        "--every",
        "5",
        "--max-frames",
        "30",
    ]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("detected 6 of 30 frames"), "{err}");
    let rows = read_mot(&det, MotKind::Detections).unwrap();
    assert!(!rows.is_empty());
    // Frames 0, 5, …, 25 of the video are MOT frames 1, 6, …, 26.
    assert!(rows.iter().all(|r| r.id == -1 && (r.frame - 1) % 5 == 0 && r.frame <= 26), "{rows:?}");
    // A road with cars and trucks: every row carries one of our class codes, most are vehicles.
    assert!(rows.iter().all(|r| r.class().is_some()));
    assert!(rows.iter().filter(|r| r.class().is_some_and(|c| c.is_vehicle())).count() * 2 > rows.len());
    let mut cap = videoio::VideoCapture::from_file(s(&overlay), videoio::CAP_FFMPEG).unwrap();
    let mut frame = opencv::core::Mat::default();
    let mut n = 0;
    while cap.read(&mut frame).unwrap() && !frame.empty() {
        assert_eq!((frame.cols(), frame.rows()), (640, 360));
        n += 1;
    }
    assert_eq!(n, 6, "overlay frames");
}

#[test]
fn resize_detects_on_the_larger_frame() {
    let test = "resize_detects_on_the_larger_frame";
    let (Some(video), Some(model)) =
        (data("data/video/traffic_overhead_640x360.mp4", test), data("models/yolox_nano.onnx", test))
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (small, big, overlay) = (dir.path().join("small.txt"), dir.path().join("big.txt"), dir.path().join("o.mp4"));
    let common = ["detect", "--video", s(&video), "--model", s(&model), "--max-frames", "3"];
    assert_eq!(run(&[&common[..], &["--out", s(&small)]].concat()).0, Some(0));
    let (code, err) =
        run(&[&common[..], &["--out", s(&big), "--resize", "1280x720", "--overlay", s(&overlay)]].concat());
    assert_eq!(code, Some(0), "{err}");
    // The same cars, at twice the coordinates (within a few pixels of resampling).
    let (a, b) = (read_mot(&small, MotKind::Detections).unwrap(), read_mot(&big, MotKind::Detections).unwrap());
    let best = a[0];
    assert!(
        b.iter().any(|r| r.frame == best.frame
            && (r.bbox.x - 2.0 * best.bbox.x).abs() < 6.0
            && (r.bbox.w - 2.0 * best.bbox.w).abs() < 6.0),
        "{best:?} not found doubled in {b:?}"
    );
    let cap = videoio::VideoCapture::from_file(s(&overlay), videoio::CAP_FFMPEG).unwrap();
    assert_eq!(cap.get(videoio::CAP_PROP_FRAME_WIDTH).unwrap(), 1280.0);
    assert_eq!(run(&[&common[..], &["--out", s(&big), "--resize", "0x5"]].concat()).0, Some(2));
}

#[test]
fn rate_keeps_frames_by_timestamp() {
    let test = "rate_keeps_frames_by_timestamp";
    let (Some(video), Some(model)) =
        (data("data/video/traffic_overhead_640x360.mp4", test), data("models/fastestdet.onnx", test))
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    // 48 frames at 23.976 fps = 2.0 s; at 6 Hz that is 12 frames.
    let (code, err) = run(&[
        "detect",
        "--video",
        s(&video),
        "--kind",
        "fastestdet",
        "--model",
        s(&model),
        "--out",
        s(&det),
        "--rate",
        "6",
        "--max-frames",
        "48",
    ]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("detected 12 of 48 frames"), "{err}");
}

#[test]
fn a_truncated_video_keeps_its_detections_and_fails_with_one_line() {
    let test = "a_truncated_video_keeps_its_detections";
    let (Some(video), Some(model)) = (data("data/video/vtest.avi", test), data("models/fastestdet.onnx", test)) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.avi");
    std::fs::write(&cut, &std::fs::read(&video).unwrap()[..3_000_000]).unwrap();
    let det = dir.path().join("det.txt");
    let (code, err) = run(&[
        "detect",
        "--video",
        s(&cut),
        "--kind",
        "fastestdet",
        "--model",
        s(&model),
        "--out",
        s(&det),
        "--every",
        "20",
    ]);
    assert_eq!(code, Some(1), "{err}");
    let last = err.lines().last().unwrap();
    assert!(last.starts_with(&format!("error: video {}: decoding stopped after frame", cut.display())), "{last}");
    let rows = read_mot(&det, MotKind::Detections).unwrap();
    assert!(rows.iter().any(|r| r.frame > 200), "detections of the good frames are written");
}

#[test]
fn a_wrong_or_missing_model_is_one_line() {
    let test = "a_wrong_or_missing_model_is_one_line";
    let (Some(video), Some(fastestdet)) =
        (data("data/video/traffic_overhead_640x360.mp4", test), data("models/fastestdet.onnx", test))
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    let (code, err) = run(&["detect", "--video", s(&video), "--model", s(&fastestdet), "--out", s(&det)]);
    assert_eq!(code, Some(1));
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("but a yolox model takes [1, 3, 416, 416]"), "{err}");
    let (code, err) = run(&["detect", "--video", s(&video), "--model", "/nonexistent/m.onnx", "--out", s(&det)]);
    assert_eq!(code, Some(1));
    assert_eq!(err.trim(), "error: model file /nonexistent/m.onnx not found");
    // No model given, none in the default folders.
    let out = vibe_edge()
        .args(["detect", "--video", s(&video), "--out", s(&det)])
        .current_dir(dir.path())
        .env("VIBE_SHARED_DIR", dir.path())
        .env("VIBE_MODELS", dir.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(err.starts_with("error: no yolox model given and yolox_nano.onnx not found in"), "{err}");
    assert!(!det.exists());
    // Nothing detected (a quiet street): a valid, empty file and a warning, exit 0.
    let (code, err) = run(&["detect", "--video", s(&video), "--out", s(&det), "--score", "1", "--max-frames", "2"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.lines().last().unwrap().starts_with("warning: no road user detected in 2 frames"), "{err}");
    assert_eq!(std::fs::read(&det).unwrap(), b"", "{err}");
    std::fs::remove_file(&det).unwrap();
    let (code, err) = run(&["detect", "--video", s(&video), "--out", s(&det), "--nms-iou", "3"]);
    assert_eq!((code, err.trim()), (Some(1), "error: --nms-iou and --merge-vehicles must be in [0, 1]"));
}
