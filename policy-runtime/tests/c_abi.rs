//! The C ABI from C: a program compiled here (`tests/c/drive.c`, against the committed header
//! and the crate's shared library) drives a scenario (three cars entering at once, a fourth
//! later, a pedestrian walking, one car removed) and prints every step's bits; the same scenario
//! through the Rust API must print the same bits. Bad calls come back as codes and messages.
//! The header is cbindgen's output for `src/ffi.rs` (checked here; `VIBE_BLESS=1` rewrites it).

mod common;

use common::{drive_in_rust, step_lines, write_policy, CRATE};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The folder holding this crate's shared library as this test's build made it (beside the
/// test binary).
fn library_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap().to_path_buf();
    assert!(deps.join("libvibe_policy.so").is_file(), "libvibe_policy.so not found in {}", deps.display());
    deps
}

#[test]
fn the_header_is_cbindgens_output_for_the_code() {
    let config = cbindgen::Config::from_file(Path::new(CRATE).join("cbindgen.toml")).unwrap();
    let mut made = Vec::new();
    cbindgen::Builder::new().with_crate(CRATE).with_config(config).generate().unwrap().write(&mut made);
    let header = Path::new(CRATE).join("include/vibe_policy.h");
    if std::env::var("VIBE_BLESS").is_ok_and(|v| v == "1") {
        std::fs::write(&header, &made).unwrap();
    }
    let committed = std::fs::read(&header).unwrap_or_default();
    assert!(
        committed == made,
        "{} is not cbindgen's output for src/ffi.rs: run VIBE_BLESS=1 cargo test -p vibe-policy --test c_abi",
        header.display()
    );
}

#[test]
fn c_drives_the_same_agents_as_rust() {
    let dir = tempfile::tempdir().unwrap();
    let (onnx, scene) = write_policy(dir.path());
    let lib = library_dir();
    let exe = dir.path().join("drive");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let built = Command::new(&cc)
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-I"])
        .arg(Path::new(CRATE).join("include"))
        .arg(Path::new(CRATE).join("tests/c/drive.c"))
        .arg("-L")
        .arg(&lib)
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .args(["-lvibe_policy", "-lm", "-o"])
        .arg(&exe)
        .output()
        .unwrap_or_else(|e| panic!("running {cc}: {e}"));
    assert!(built.status.success(), "compiling drive.c: {}", String::from_utf8_lossy(&built.stderr));
    // cargo's LD_LIBRARY_PATH may name target/debug/, where an older copy of the library can lie
    // (cargo copies it there only for `cargo build`): the program uses the one it was linked with
    let ran = Command::new(&exe).arg(&onnx).arg(&scene).env_remove("LD_LIBRARY_PATH").output().unwrap();
    let stdout = String::from_utf8_lossy(&ran.stdout);
    assert!(ran.status.success(), "drive.c failed: {}\n{stdout}", String::from_utf8_lossy(&ran.stderr));
    let from_c = step_lines(&stdout);
    let from_rust = drive_in_rust(&onnx, &scene);
    let rows = from_rust.lines().count();
    assert!(rows > 150, "{rows} rows");
    assert_eq!(from_c, from_rust, "the C program and the Rust API disagree");
    // the agents moved, met the checks, and the removed one left
    assert!(from_rust.lines().any(|l| l.starts_with("31 ")) && !from_rust.lines().any(|l| l.starts_with("31 1 ")));
}
