//! `vibe-edge quantize` and `vibe-edge agree` as a user meets them: an int8 model calibrated
//! on a few frames of a real video, the agreement line, and one-line errors for bad input.

use std::path::{Path, PathBuf};
use std::process::Command;

fn data(relative: &str, test: &str) -> Option<PathBuf> {
    vibe_shared::testdata::require(relative, test)
}

fn run(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vibe-edge")).args(args).output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The venv Python that `vibe-edge quantize` calls, or a skip line.
fn venv_ready(test: &str) -> bool {
    let py = vibe_edge::detect::quantize::python();
    let ok =
        Command::new(&py).args(["-c", "import onnxruntime.quantization"]).output().is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            !vibe_shared::testdata::in_ci(),
            "{test}: Python {} lacks onnxruntime (run scripts/setup)",
            py.display()
        );
        eprintln!("skipped {test}: Python {} lacks onnxruntime (run scripts/setup)", py.display());
    }
    ok
}

#[test]
fn quantize_writes_an_int8_model_and_checks_it_on_other_frames() {
    let test = "quantize_writes_an_int8_model_and_checks_it_on_other_frames";
    let (Some(video), Some(model)) =
        (data("data/video/traffic_overhead_640x360.mp4", test), data("models/yolox_nano.onnx", test))
    else {
        return;
    };
    if !venv_ready(test) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let int8 = dir.path().join("models/int8.onnx");
    let calib = dir.path().join("calib.npy");
    // Few frames to stay fast; the threshold is off (a 4-frame calibration is not the point).
    let (code, stdout, err) = run(&[
        "quantize",
        "--video",
        s(&video),
        "--model",
        s(&model),
        "--out",
        s(&int8),
        "--recipe",
        "qdq-all",
        "--frames",
        "4",
        "--every",
        "20",
        "--keep-calib",
        s(&calib),
        "--agree-frames",
        "4",
        "--min-f1",
        "0",
        "--threads",
        "1",
        "--markdown",
    ]);
    assert_eq!(code, Some(0), "{err}");
    assert!(int8.is_file(), "no int8 model written: {err}");
    // The calibration tensors: 4 frames of 3×416×416 float32 after the 128-byte header.
    assert_eq!(std::fs::metadata(&calib).unwrap().len(), 128 + 4 * 3 * 416 * 416 * 4, "{err}");
    // Calibration on frames 0, 20, 40, 60; the check starts after them, at frame 80.
    assert!(err.contains("calibration: 4 frames") && err.contains("from frame 80"), "{err}");
    assert!(err.contains("F1 ") && err.contains("candidate / reference = "), "{err}");
    assert_eq!(stdout.lines().filter(|l| l.starts_with("| int8.onnx | 1 | 4 |")).count(), 1, "{stdout}");
    // The int8 file holds quantised operators.
    let bytes = std::fs::read(&int8).unwrap();
    assert!(bytes.windows(13).any(|w| w == b"QuantizeLinea"), "no QuantizeLinear in the int8 model");
}

#[test]
fn agree_of_a_model_with_itself_is_perfect_and_the_threshold_fails_loudly() {
    let test = "agree_of_a_model_with_itself_is_perfect_and_the_threshold_fails_loudly";
    let (Some(video), Some(model)) = (data("data/video/vtest.avi", test), data("models/yolox_nano.onnx", test)) else {
        return;
    };
    let (code, stdout, err) = run(&[
        "agree",
        "--video",
        s(&video),
        "--reference",
        s(&model),
        "--candidate",
        s(&model),
        "--frames",
        "3",
        "--every",
        "50",
        "--threads",
        "1",
        "--warmup",
        "1",
        "--markdown",
        "--min-f1",
        "1.0",
    ]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("on 3 frames") && err.contains("F1 1.000, precision 1.000, recall 1.000"), "{err}");
    let row: Vec<&str> = stdout.lines().next().unwrap_or_default().split('|').map(str::trim).collect();
    assert_eq!(&row[1..4], &["yolox_nano.onnx", "1", "3"], "{stdout}");
    // FastestDet as the candidate of a YOLOX reference: a wrong kind is one line, not a panic.
    let Some(fastest) = data("models/fastestdet.onnx", test) else { return };
    let (code, _, err) =
        run(&["agree", "--video", s(&video), "--reference", s(&model), "--candidate", s(&fastest), "--frames", "1"]);
    assert_eq!(code, Some(1));
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("wrong --kind or wrong file"), "{err}");
}

#[test]
fn bad_input_is_one_line() {
    let test = "bad_input_is_one_line";
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.onnx");
    let out = dir.path().join("int8.onnx");
    let (code, _, err) = run(&["quantize", "--video", "v.mp4", "--model", s(&missing), "--out", s(&out)]);
    assert_eq!(code, Some(1));
    assert_eq!(err.trim(), format!("error: model file {} not found", missing.display()));
    let Some(video) = data("data/video/vtest.avi", test) else { return };
    let Some(model) = data("models/yolox_nano.onnx", test) else { return };
    let (code, _, err) =
        run(&["agree", "--video", s(&video), "--reference", s(&model), "--candidate", s(&missing), "--frames", "1"]);
    assert_eq!((code, err.trim()), (Some(1), format!("error: model file {} not found", missing.display()).as_str()));
    if !venv_ready(test) {
        return;
    }
    let (code, _, err) = run(&[
        "quantize",
        "--video",
        s(&video),
        "--model",
        s(&model),
        "--out",
        s(&out),
        "--frames",
        "1",
        "--recipe",
        "no-such-recipe",
    ]);
    assert_eq!(code, Some(1));
    assert_eq!(err.lines().filter(|l| l.starts_with("error:")).count(), 1, "{err}");
    assert!(err.contains("unknown recipe 'no-such-recipe'"), "{err}");
    // A video with no frame past --start.
    let (code, _, err) =
        run(&["quantize", "--video", s(&video), "--model", s(&model), "--out", s(&out), "--start", "100000"]);
    assert_eq!(code, Some(1));
    assert!(err.contains("no frame in the selection"), "{err}");
}
