//! The `vibe-edge` binary as a user meets it.

use std::process::Command;

fn vibe_edge() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vibe-edge"))
}

#[test]
fn help_names_the_commands() {
    let out = vibe_edge().arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("doctor"), "{text}");
    assert!(text.contains("Usage: vibe-edge"), "{text}");
}

#[test]
fn doctor_passes_on_a_set_up_host() {
    let out = vibe_edge().arg("doctor").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "doctor failed:\n{text}\n{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(text.lines().filter(|l| l.starts_with("ok ")).count(), 3, "{text}");
}

#[test]
fn missing_onnx_runtime_is_one_line_that_says_what_to_run() {
    let out =
        vibe_edge().arg("doctor").env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so.1.31.1").output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().find(|l| l.contains("onnxruntime")).expect("an onnxruntime line");
    assert!(line.starts_with("FAIL"), "{line}");
    assert!(line.contains("/nonexistent/libonnxruntime.so.1.31.1") && line.contains("run scripts/setup"), "{line}");
    // The other checks still run and pass.
    assert_eq!(text.lines().filter(|l| l.starts_with("ok ")).count(), 2, "{text}");
}
