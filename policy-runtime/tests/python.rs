//! The Python module (`import vibe_policy`, built into .deps/venv by scripts/setup with maturin)
//! drives the scenario of the C test and prints the same bits as the Rust API; bad input raises
//! the right exceptions. Without the module: skipped, except under `CI=true`.

mod common;

use common::{drive_in_rust, write_policy, CRATE};
use std::path::Path;
use std::process::Command;

#[test]
fn python_drives_the_same_agents_as_rust() {
    let python = std::env::var("VIBE_PYTHON").unwrap_or_else(|_| "python3".into());
    let probe = Command::new(&python).args(["-c", "import vibe_policy"]).output();
    if !probe.as_ref().is_ok_and(|o| o.status.success()) {
        let why = probe.map_or_else(|e| e.to_string(), |o| String::from_utf8_lossy(&o.stderr).trim().to_string());
        assert!(!vibe_shared::testdata::in_ci(), "{python} cannot import vibe_policy (scripts/setup builds it): {why}");
        eprintln!("skipped python_drives_the_same_agents_as_rust: {python} cannot import vibe_policy ({why}); run scripts/setup");
        return;
    }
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
    let error = stdout.lines().find(|l| l.starts_with("error: ")).unwrap();
    assert!(error.contains("/nonexistent/policy.onnx: not found"), "{error}");
    let refused = stdout.lines().find(|l| l.starts_with("refused: ")).unwrap();
    assert!(refused.contains("road user 100 appears twice"), "{refused}");
    let from_python: String = stdout
        .lines()
        .filter(|l| !l.starts_with("error: ") && !l.starts_with("refused: "))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(from_python, drive_in_rust(&onnx, &scene), "the Python module and the Rust API disagree");
}
