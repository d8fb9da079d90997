//! The `vibe-train` binary as a user meets it.

use std::process::Command;

#[test]
fn help_and_doctor() {
    let bin = env!("CARGO_BIN_EXE_vibe-train");
    let out = Command::new(bin).arg("--help").output().unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("doctor"));

    let out = Command::new(bin).arg("doctor").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "doctor failed:\n{text}\n{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(text.lines().filter(|l| l.starts_with("ok ")).count(), 2, "{text}");
}
