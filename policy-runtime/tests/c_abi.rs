//! The C ABI from C: a program compiled here (`tests/c/drive.c`, against the committed header
//! and the crate's shared library) drives a scenario (three cars entering at once, a fourth
//! later, a pedestrian walking, one car removed) and prints every step's bits; the same scenario
//! through the Rust API must print the same bits. Bad calls come back as codes and messages.
//! The header is cbindgen's output for `src/ffi.rs` (checked here; `VIBE_BLESS=1` rewrites it).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use vibe_policy::{AgentSpec, GoalSpec, RoadUser, RoadUserClass, Runtime, State};
use vibe_shared::onnx::{Dim, ElemType, GraphBuilder};
use vibe_sim::obs::{Motion, ObsLayout};

const CRATE: &str = env!("CARGO_MANIFEST_DIR");

/// A small policy (a linear layer: on at 0.4 m a step, steering by the goal's bearing) with its
/// sidecar, and the built-in roundabout, written into `dir`.
fn write_policy(dir: &Path) -> (PathBuf, PathBuf) {
    let layout = ObsLayout {
        lidar: vibe_sim::lidar::LidarConfig::default(),
        stack: 4,
        exit_ids: vec![1, 2, 3, 4],
        dt: 1.0 / 15.0,
        route_ahead_m: Vec::new(),
        motion: Motion::Chord,
        pace: true,
        pace_default_mps: Some(4.0),
        path: true,
    };
    let len = layout.len();
    let mut w = vec![0.0f32; 2 * len];
    let tail = layout.lidar_len();
    w[len + tail + 5] = 0.3; // left ∝ sine of the goal's bearing
    w[len + tail + 2] = 0.01; // and a little with speed
    w[2 * 64 + 5] = -0.05; // forward: a touch of the nearest-agent beam ahead (oldest scan)
    let mut g = GraphBuilder::new("test_policy");
    let x = g.input("observation", ElemType::F32, &[Dim::param("batch"), Dim::Fixed(len as i64)]);
    let wn = g.initializer_f32("w", &[2, len as i64], &w);
    let bn = g.initializer_f32("b", &[2], &[0.4, 0.0]);
    let y = g.gemm(&x, &wn, Some(&bn), true);
    g.rename(&y, "displacement");
    g.output("displacement", ElemType::F32, &[Dim::param("batch"), Dim::Fixed(2)]);
    let model = g.build(17, "c_abi test", &[]).unwrap();
    let onnx = dir.join("policy.onnx");
    std::fs::write(&onnx, model.to_bytes()).unwrap();
    let mut v = serde_json::to_value(layout.sidecar()).unwrap();
    v["layout"] = serde_json::to_value(&layout).unwrap();
    v["simulator"] = serde_json::json!({"exit_match_m": 8.0, "goal_radius_m": 3.0, "offroad_tolerance_m": 1.0});
    v["format"] = "vibe policy".into();
    v["onnx"] = serde_json::json!({"opset": 17, "input": "observation", "output": "displacement"});
    v["training"] = serde_json::json!({"algorithm": "linear test"});
    std::fs::write(dir.join("policy.json"), v.to_string()).unwrap();
    let scene = dir.join("scene.geojson");
    std::fs::copy(Path::new(CRATE).join("../sim/tests/fixtures/roundabout.geojson"), &scene).unwrap();
    (onnx, scene)
}

fn bits(v: f64) -> String {
    format!("{:016x}", v.to_bits())
}

/// The scenario of drive.c through the Rust API, printed as drive.c prints it.
fn drive_in_rust(onnx: &Path, scene: &Path) -> String {
    let mut out = String::new();
    let mut rt = Runtime::load(onnx, scene).unwrap();
    let _ = writeln!(out, "dt {}", bits(rt.dt()));
    let car = |id: u64, x: f64, y: f64, psi: f64, exit: u32| AgentSpec {
        user: RoadUser {
            id,
            class: RoadUserClass::Car,
            length: 4.5,
            width: 1.8,
            state: State { x, y, vx: 6.0 * psi.cos(), vy: 6.0 * psi.sin(), psi },
        },
        goal: GoalSpec::Exit(exit),
        reach_m: None,
        pace: None,
    };
    let pi = std::f64::consts::PI;
    for step in 0..60 {
        let t = f64::from(step) * rt.dt();
        let walker = RoadUser {
            id: 100,
            class: RoadUserClass::Pedestrian,
            length: 0.5,
            width: 0.5,
            state: State { x: -5.0 + 1.2 * t, y: -12.0, vx: 1.2, vy: 0.0, psi: 0.0 },
        };
        let mut entering = Vec::new();
        if step == 0 {
            entering.extend([car(1, -40.0, -2.0, 0.0, 2), car(2, -2.0, -40.0, pi / 2.0, 3), car(3, 40.0, 2.0, pi, 4)]);
        }
        if step == 10 {
            entering.push(car(4, 2.0, 40.0, -pi / 2.0, 1));
        }
        if step == 30 {
            rt.remove(1).unwrap();
        }
        for s in rt.step(&[walker], &entering).unwrap() {
            let f = |b: bool| u8::from(b);
            let _ = writeln!(
                out,
                "{step} {} {}{}{}{} {} {} {} {} {} {} {}",
                s.id,
                f(s.entered),
                f(s.sensed.collided),
                f(s.sensed.offroad),
                f(s.sensed.goal),
                bits(s.action[0]),
                bits(s.action[1]),
                bits(s.state.x),
                bits(s.state.y),
                bits(s.state.vx),
                bits(s.state.vy),
                bits(s.state.psi)
            );
        }
    }
    out
}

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
    let error = stdout.lines().find(|l| l.starts_with("error: ")).unwrap();
    assert!(error.contains("/nonexistent/policy.onnx") && error.contains("not found"), "{error}");
    let refused = stdout.lines().find(|l| l.starts_with("refused: ")).unwrap();
    assert!(refused.contains("road user 100 appears twice"), "{refused}");
    let from_c: String = stdout
        .lines()
        .filter(|l| !l.starts_with("error: ") && !l.starts_with("refused: "))
        .map(|l| format!("{l}\n"))
        .collect();
    let from_rust = drive_in_rust(&onnx, &scene);
    let rows = from_rust.lines().count();
    assert!(rows > 150, "{rows} rows");
    assert_eq!(from_c, from_rust, "the C program and the Rust API disagree");
    // the agents moved, met the checks, and the removed one left
    assert!(from_rust.lines().any(|l| l.starts_with("31 ")) && !from_rust.lines().any(|l| l.starts_with("31 1 ")));
}
