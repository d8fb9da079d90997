//! The house rules of the workspace layout, checked: the edge never links libtorch, the trainer
//! never links OpenCV or ONNX Runtime, and `vibe-shared` knows none of the native stacks.

use std::process::Command;

fn dependencies(package: &str) -> Vec<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["tree", "--locked", "--offline", "-e", "normal", "--prefix", "none", "--format", "{p}", "-p", package])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run cargo tree");
    assert!(out.status.success(), "cargo tree failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect()
}

fn assert_free_of(package: &str, forbidden: &[&str]) {
    let deps = dependencies(package);
    assert!(deps.len() > 3, "cargo tree listed too little for {package}: {deps:?}");
    for f in forbidden {
        assert!(!deps.iter().any(|d| d == f), "{package} depends on {f}");
    }
}

#[test]
fn edge_never_links_libtorch() {
    assert_free_of("vibe-edge", &["tch", "torch-sys"]);
    assert!(dependencies("vibe-edge").iter().any(|d| d == "ort"), "the edge uses ort");
}

#[test]
fn trainer_never_links_opencv_or_onnxruntime() {
    assert_free_of("vibe-trainer", &["opencv", "ort", "ort-sys", "iceoryx2"]);
    assert!(dependencies("vibe-trainer").iter().any(|d| d == "tch"), "the trainer uses tch");
}

#[test]
fn shared_and_calib_know_no_native_stack() {
    for p in ["vibe-shared", "vibe-calib"] {
        assert_free_of(p, &["tch", "torch-sys", "opencv", "ort", "iceoryx2"]);
    }
}
