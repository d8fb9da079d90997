//! The Python module (`import vibe_policy`, built into .deps/venv by scripts/setup with maturin)
//! drives the scenario of the C test and prints the same bits as the Rust API; bad input raises
//! the right exceptions. Without the module: skipped, except under `CI=true`.

mod common;

use common::{drive_in_rust, python_with, step_lines, write_policy, CRATE};
use std::path::Path;
use std::process::Command;

#[test]
fn python_drives_the_same_agents_as_rust() {
    let Some(python) = python_with("vibe_policy", "python_drives_the_same_agents_as_rust") else { return };
    let dir = tempfile::tempdir().unwrap();
    let (onnx, scene) = write_policy(dir.path());
    let ran = Command::new(&python)
        .arg(Path::new(CRATE).join("tests/python/drive.py"))
        .arg(&onnx)
        .arg(&scene)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&ran.stdout);
    assert!(ran.status.success(), "drive.py failed: {}\n{stdout}", String::from_utf8_lossy(&ran.stderr));
    assert!(stdout.contains("error: /nonexistent/policy.onnx: not found"), "{stdout}");
    let from_python = step_lines(&stdout);
    assert_eq!(from_python, drive_in_rust(&onnx, &scene), "the Python module and the Rust API disagree");
}
