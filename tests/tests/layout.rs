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

/// What a simulator embeds stays light: the policy runtime links ONNX Runtime (through
/// `vibe-ort`) and the simulator core, never libtorch, OpenCV, iceoryx2 or the trainer.
#[test]
fn the_policy_runtime_links_no_trainer_and_no_heavy_stack() {
    assert_free_of(
        "vibe-policy",
        &["tch", "torch-sys", "opencv", "iceoryx2", "vibe-trainer", "vibe-edge", "vibe-calib"],
    );
    assert!(dependencies("vibe-policy").iter().any(|d| d == "ort"), "the runtime uses ort");
    assert_free_of("vibe-ort", &["tch", "torch-sys", "opencv", "iceoryx2"]);
}

#[test]
fn shared_and_calib_know_no_native_stack() {
    for p in ["vibe-shared", "vibe-calib"] {
        assert_free_of(p, &["tch", "torch-sys", "opencv", "ort", "iceoryx2"]);
    }
}

/// Every `.rs` file under the workspace's crates' `src/` (path relative to the workspace, text).
fn sources() -> Vec<(String, String)> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut out = Vec::new();
    let mut stack: Vec<std::path::PathBuf> =
        ["shared/src", "calib/src", "sim/src", "ort/src", "policy-runtime/src", "edge/src", "trainer/src"]
            .iter()
            .map(|d| root.join(d))
            .collect();
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
            let path = entry.expect("directory entry").path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(&root).expect("under the root").to_string_lossy().replace('\\', "/");
                out.push((rel, std::fs::read_to_string(&path).expect("read a source file")));
            }
        }
    }
    assert!(out.len() > 50, "found too few sources: {}", out.len());
    out
}

/// The heading-from-velocity rule is written once, in `vibe-shared` (edge and trainer must give
/// the same row the same heading), and so is the seeded generator.
#[test]
fn shared_rules_live_once() {
    let src = sources();
    let heading_consts: Vec<&str> = src
        .iter()
        .filter(|(_, t)| t.lines().any(|l| l.contains("const ") && l.contains("HEADING") && l.contains("SPEED")))
        .map(|(p, _)| p.as_str())
        .collect();
    assert_eq!(heading_consts, ["shared/src/motion.rs"], "the heading speed threshold is defined elsewhere too");
    let generators: Vec<&str> =
        src.iter().filter(|(_, t)| t.contains("pub struct SplitMix64")).map(|(p, _)| p.as_str()).collect();
    assert_eq!(generators, ["shared/src/rng.rs"]);
    for (p, t) in &src {
        assert!(!t.contains("vibe_calib::rng"), "{p} takes the generator from the camera crate");
    }
}

/// The edge's floors, bottom up: the wire types (`wire.rs`), detection and tracking, the
/// exporter, then the pipeline that joins them. Nothing imports a floor above its own.
#[test]
fn edge_modules_import_nothing_above_them() {
    let src = sources();
    let check = |floor: &str, above: &[&str]| {
        for (p, t) in src.iter().filter(|(p, _)| p.starts_with(floor)) {
            for a in above {
                assert!(!t.contains(&format!("crate::{a}")), "{p} imports crate::{a}, a floor above it");
            }
        }
    };
    check("edge/src/wire.rs", &["track", "detect", "export", "pipeline", "supervisor"]);
    check("edge/src/track/", &["export", "pipeline", "supervisor"]);
    check("edge/src/detect/", &["export", "pipeline", "supervisor"]);
    check("edge/src/export/", &["pipeline", "supervisor"]);
}

/// The simulator core is its own crate (`vibe-sim`), shared by the trainer and the policy
/// runtime: it links no native stack and knows nothing of the trainer (the synthetic world built
/// on it, the learners), so a simulator can take it without libtorch.
#[test]
fn the_simulator_core_stands_alone() {
    assert_free_of(
        "vibe-sim",
        &["vibe-trainer", "tch", "torch-sys", "opencv", "ort", "iceoryx2", "vibe-edge", "vibe-calib"],
    );
    let src = sources();
    let core: Vec<&(String, String)> = src.iter().filter(|(p, _)| p.starts_with("sim/src/")).collect();
    assert!(core.len() >= 10, "{} files in sim/src/", core.len());
    for (p, t) in core {
        let code: String = t.lines().filter(|l| !l.trim_start().starts_with("//")).collect();
        assert!(!code.contains("vibe_trainer") && !code.contains("synth::"), "{p} reaches into the trainer");
    }
    let mut trainer_sim: Vec<&str> =
        src.iter().filter(|(p, _)| p.starts_with("trainer/src/sim/")).map(|(p, _)| p.as_str()).collect();
    trainer_sim.sort_unstable();
    assert_eq!(
        trainer_sim,
        ["trainer/src/sim/bench.rs", "trainer/src/sim/mod.rs"],
        "simulator code grew back in the trainer"
    );
}

/// A newcomer can read any file in one sitting: no source file is longer than 800 lines.
#[test]
fn no_source_file_exceeds_800_lines() {
    let long: Vec<(String, usize)> =
        sources().into_iter().map(|(p, t)| (p, t.lines().count())).filter(|(_, n)| *n > 800).collect();
    assert!(long.is_empty(), "source files over 800 lines: {long:?}");
}

/// The binaries only parse and dispatch: their commands live in the libraries' `cli` modules.
#[test]
fn the_binaries_are_thin() {
    for (p, t) in sources().iter().filter(|(p, _)| p.ends_with("/main.rs")) {
        let n = t.lines().count();
        assert!(n <= 120, "{p} has {n} lines: move its commands into the library's cli module");
    }
}

/// "metrics" names one thing: the behaviour metrics of the trainer's evaluation. Tracking scores
/// are `vibe_shared::mot_metrics`, the edge's Prometheus endpoint `vibe_edge::telemetry`.
#[test]
fn metrics_names_one_thing() {
    for (p, t) in sources().iter().filter(|(p, _)| p.ends_with("/lib.rs") || p.ends_with("/mod.rs")) {
        for line in t.lines().map(str::trim) {
            if line == "pub mod metrics;" || line == "mod metrics;" {
                assert_eq!(p, "trainer/src/eval/mod.rs", "{p} declares another module named metrics");
            }
        }
    }
}

/// Test helpers are built only for tests: `vibe_shared::alloc_count` and `vibe_shared::testdata`
/// (whose lookup panics under CI) sit behind the `test-support` feature, only dev-dependencies
/// turn it on, and no library source uses the allocator (the compiler keeps `testdata` out of
/// library code: without the feature it does not exist).
#[test]
fn test_helpers_stay_out_of_the_libraries() {
    let srcs = sources();
    let lib = &srcs.iter().find(|(p, _)| p == "shared/src/lib.rs").expect("shared/src/lib.rs").1;
    assert!(lib.contains("#[cfg(feature = \"test-support\")]\npub mod alloc_count;"), "alloc_count is not gated");
    assert!(lib.contains("#[cfg(any(test, feature = \"test-support\"))]\npub mod testdata;"), "testdata is not gated");
    for (p, t) in &srcs {
        if p != "shared/src/lib.rs" && p != "shared/src/alloc_count.rs" {
            assert!(!t.contains("alloc_count"), "{p} uses the test-only allocator");
        }
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for krate in ["calib", "edge", "trainer", "tests", "sim", "ort", "policy-runtime"] {
        let manifest = std::fs::read_to_string(root.join(krate).join("Cargo.toml")).expect("read a manifest");
        let normal = manifest.split("[dev-dependencies]").next().unwrap_or_default();
        assert!(!normal.contains("test-support"), "{krate} turns test-support on outside its dev-dependencies");
    }
}
