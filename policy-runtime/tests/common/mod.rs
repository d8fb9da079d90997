//! The scenario the C and Python tests drive, and a small policy for it.

#![allow(dead_code)]

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use vibe_policy::{AgentSpec, GoalSpec, RoadUser, RoadUserClass, Runtime, State};
use vibe_shared::onnx::{Dim, ElemType, GraphBuilder};
use vibe_sim::obs::{Motion, ObsLayout};

pub const CRATE: &str = env!("CARGO_MANIFEST_DIR");

/// A small policy (a linear layer: on at 0.4 m a step, steering by the goal's bearing) with its
/// sidecar, and the built-in roundabout, written into `dir`.
pub fn write_policy(dir: &Path) -> (PathBuf, PathBuf) {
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
        path_priority: false,
        shield: false,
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

pub fn bits(v: f64) -> String {
    format!("{:016x}", v.to_bits())
}

/// The scenario of drive.c through the Rust API, printed as drive.c prints it.
pub fn drive_in_rust(onnx: &Path, scene: &Path) -> String {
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

/// Two cars and a pedestrian for 4 s at 15 Hz, as trajectory CSV.
pub fn window_csv() -> String {
    let mut s = String::from("track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n");
    for f in 0..60u32 {
        let t = f64::from(f) / 15.0;
        s += &format!("1,{f},{},car,{},-2,6,0,0,4.5,1.8\n", (t * 1000.0).round(), -40.0 + 6.0 * t);
        if f >= 10 {
            s += &format!(
                "2,{f},{},car,-2,{},0,6,1.5707963267948966,4.5,1.8\n",
                (t * 1000.0).round(),
                -40.0 + 6.0 * (t - 0.667)
            );
        }
        s += &format!("100,{f},{},pedestrian,{},-12,1.2,0,0,0.5,0.5\n", (t * 1000.0).round(), -5.0 + 1.2 * t);
    }
    s
}

/// The project's Python (`$VIBE_PYTHON`) when it can import `modules`; `None` (the test is
/// skipped, saying why) when it cannot, except under `CI=true`, where that fails the test.
pub fn python_with(modules: &str, test: &str) -> Option<String> {
    let python = std::env::var("VIBE_PYTHON").unwrap_or_else(|_| "python3".into());
    let probe = std::process::Command::new(&python).args(["-c", &format!("import {modules}")]).output();
    if probe.as_ref().is_ok_and(|o| o.status.success()) {
        return Some(python);
    }
    let why = probe.map_or_else(|e| e.to_string(), |o| String::from_utf8_lossy(&o.stderr).trim().to_string());
    assert!(!vibe_shared::testdata::in_ci(), "{python} cannot import {modules} (scripts/setup installs them): {why}");
    eprintln!("skipped {test}: {python} cannot import {modules} ({why}); run scripts/setup");
    None
}

/// The scenario's printout (drive.c's or drive.py's): checks its error and refusal lines and
/// returns the step lines.
pub fn step_lines(stdout: &str) -> String {
    let error = stdout.lines().find(|l| l.starts_with("error: ")).expect("an error line");
    assert!(error.contains("/nonexistent/policy.onnx") && error.contains("not found"), "{error}");
    let refused = stdout.lines().find(|l| l.starts_with("refused: ")).expect("a refusal line");
    assert!(refused.contains("road user 100 appears twice"), "{refused}");
    stdout
        .lines()
        .filter(|l| !l.starts_with("error: ") && !l.starts_with("refused: "))
        .map(|l| format!("{l}\n"))
        .collect()
}
