//! A policy exported by `vibe-train` runs in ONNX Runtime exactly as in libtorch: the file
//! (normaliser inside) is run with ort on 1000 random observations and matches tch's forward
//! pass to 1e-5; the sidecar describes the same layout (route waypoints, then the pace).

use tch::{Device, Kind, Tensor};
use vibe_edge::runtime::{run_single_f32, session_from_bytes};
use vibe_trainer::learn::export::{policy_onnx, sidecar, Provenance};
use vibe_trainer::learn::net::{matrix, seeded, values, NetConfig, Policy, Shape};
use vibe_trainer::sim::lidar::LidarConfig;
use vibe_trainer::sim::obs::{Motion, ObsLayout, SimRules, ROUTE_AHEAD_M};
use vibe_trainer::sim::routes::{Route, Routes, RoutesFile, ROUTES_VERSION};

/// The layout both tests export: every observation block on, the rule of priority and the
/// shield as asked.
fn layout(path_priority: bool, shield: bool) -> ObsLayout {
    ObsLayout {
        lidar: LidarConfig::default(),
        stack: 4,
        exit_ids: vec![1, 2, 3, 4],
        dt: 1.0 / 15.0,
        route_ahead_m: ROUTE_AHEAD_M.to_vec(),
        motion: Motion::Chord,
        pace: true,
        pace_default_mps: Some(4.2),
        path: true,
        path_priority,
        shield,
    }
}

#[test]
fn exported_policy_matches_tch_in_onnx_runtime() {
    let layout = layout(false, false);
    let shape = Shape::of(&layout);
    let mut policy = seeded(21, || Policy::new(shape, &NetConfig::default(), Device::Cpu));
    // a normaliser with non-trivial statistics, and weights away from their initialisation
    let fit = Tensor::rand([4096, shape.len()], (Kind::Float, Device::Cpu)) * 3.0 - 1.0;
    policy.norm.update(&fit);
    tch::no_grad(|| {
        for (_, mut t) in policy.vs.variables() {
            if t.requires_grad() {
                let moved = &t + Tensor::randn(t.size(), (Kind::Float, Device::Cpu)) * 0.1;
                t.copy_(&moved);
            }
        }
    });
    let n = 1000usize;
    let len = layout.len();
    let obs: Vec<f32> = values(&(Tensor::rand([n as i64, len as i64], (Kind::Float, Device::Cpu)) * 4.0 - 2.0));
    let want = values(&tch::no_grad(|| policy.mean(&policy.norm.apply(&matrix(&obs, len, Device::Cpu)))));

    let model = policy_onnx(&policy, &layout, &[("vibe.test", "1")]).expect("graph");
    let mut session = session_from_bytes(&model.to_bytes(), 1).expect("ort session");
    let (out_shape, got) = run_single_f32(&mut session, &[n, len], &obs).expect("run");
    assert_eq!(out_shape, vec![n as i64, 2]);
    let worst = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    println!("max |ort - tch| over {n} observations: {worst:e}");
    assert!(worst < 1e-5, "ort and tch disagree by {worst}");
    assert!(want.iter().any(|v| v.abs() > 1e-3), "the outputs should not all be ~0");

    let routes = Routes::from_file(RoutesFile {
        version: ROUTES_VERSION,
        match_m: 8.0,
        routes: vec![Route { entry: Some(1), exit: Some(2), tracks: 5, points: vec![[0.0, 0.0], [10.0, 0.0]] }],
    })
    .unwrap();
    let rules = SimRules { exit_match_m: 8.0, goal_radius_m: 3.0, offroad_tolerance_m: 1.0 };
    let side = sidecar(&layout, &routes, rules, Provenance { algorithm: "horizon-gail", seed: 1, epochs: 10 });
    assert_eq!(side["layout_version"], 4);
    assert_eq!(side["observation"]["length"], len);
    assert_eq!(side["observation"]["route_waypoints"]["offset"], len - 7 - 2 * ROUTE_AHEAD_M.len());
    assert_eq!(side["observation"]["pace"]["offset"], len - 7);
    assert_eq!(side["observation"]["path_ahead"]["offset"], len - 6);
    assert_eq!(side["observation"]["path_ahead"]["fields"][0]["name"], "path_gap");
    assert_eq!(side["observation"]["pace"]["default_mps"], 4.2);
    assert_eq!(side["routes"]["routes"][0]["points"][1], serde_json::json!([10.0, 0.0]));
    assert_eq!(side["observation"]["lidar"]["shape"], serde_json::json!([4, 4, 64]));
    assert_eq!(side["onnx"]["input"], "observation");
    assert_eq!(side["action"]["length"], 2);
    assert_eq!(side["training"]["algorithm"], "horizon-gail");
    // the machine-readable parts the policy runtime reads
    let back: ObsLayout = serde_json::from_value(side["layout"].clone()).unwrap();
    assert_eq!(back, layout);
    let back: SimRules = serde_json::from_value(side["simulator"].clone()).unwrap();
    assert_eq!(back, rules);
}

/// With the shield on, the exported graph gives what `Shield::apply` makes of tch's output, on
/// observations whose speed and path-ahead values cover every branch (nothing on the route,
/// within the standstill gap, a leader driving away, a car standing close ahead, a point of the
/// route taken within 1 or 2 s or none).
#[test]
fn the_exported_shield_matches_the_trainers() {
    let layout = layout(true, true);
    let shield = vibe_trainer::sim::shield::Shield::of(&layout).expect("a shield");
    let shape = Shape::of(&layout);
    let policy = seeded(5, || Policy::new(shape, &NetConfig::default(), Device::Cpu));
    // a head that drives forward 0-1.2 m per step, so that the limit bites
    tch::no_grad(|| {
        for (name, mut t) in policy.vs.variables() {
            if name == "head.bias" {
                let b = Tensor::from_slice(&[0.6f32, 0.05]);
                t.copy_(&b);
            } else if name == "head.weight" {
                let w = Tensor::randn(t.size(), (Kind::Float, Device::Cpu)) * 0.3;
                t.copy_(&w);
            }
        }
    });
    let n = 2000usize;
    let len = layout.len();
    let mut obs: Vec<f32> = values(&(Tensor::rand([n as i64, len as i64], (Kind::Float, Device::Cpu)) * 2.0 - 1.0));
    let mut rng = vibe_shared::rng::SplitMix64::new(3);
    for row in obs.chunks_exact_mut(len) {
        row[shield.speed] = (rng.uniform() * 12.0) as f32;
        row[shield.gap] = if rng.uniform() < 0.2 { 1.0 } else { (rng.uniform() * 0.6) as f32 };
        row[shield.gap + 1] = (rng.uniform() * 16.0 - 12.0) as f32;
        for k in 0..shield.soon {
            row[shield.gap + vibe_trainer::sim::shield::SOON_OFFSET + k] =
                if rng.uniform() < 0.6 { 1.0 } else { (rng.uniform() * 0.6) as f32 };
        }
    }
    let mut want: Vec<[f64; 2]> =
        values(&tch::no_grad(|| policy.mean(&policy.norm.apply(&matrix(&obs, len, Device::Cpu)))))
            .chunks(2)
            .map(|a| [a[0] as f64, a[1] as f64])
            .collect();
    let unshielded = want.clone();
    shield.apply_rows(&obs, len, &mut want);
    let limited = want.iter().zip(&unshielded).filter(|(a, b)| a[0] < b[0] - 1e-3).count();
    assert!(limited > n / 10 && limited < n * 9 / 10, "{limited} of {n} limited: the test should cover both");

    let model = policy_onnx(&policy, &layout, &[]).expect("graph");
    let mut session = session_from_bytes(&model.to_bytes(), 1).expect("ort session");
    let (_, got) = run_single_f32(&mut session, &[n, len], &obs).expect("run");
    let worst = got
        .chunks(2)
        .zip(&want)
        .map(|(g, w)| (g[0] as f64 - w[0]).abs().max((g[1] as f64 - w[1]).abs()))
        .fold(0.0, f64::max);
    println!("max |ort - shielded tch| over {n} observations ({limited} limited): {worst:e}");
    assert!(worst < 1e-5, "the exported shield and the trainer's disagree by {worst}");
    let rules = SimRules { exit_match_m: 8.0, goal_radius_m: 3.0, offroad_tolerance_m: 1.0 };
    let routes = Routes::from_file(RoutesFile { version: ROUTES_VERSION, match_m: 8.0, routes: Vec::new() }).unwrap();
    let side = sidecar(&layout, &routes, rules, Provenance { algorithm: "bc", seed: 1, epochs: 1 });
    assert!(side["action"]["shield"].as_str().is_some_and(|s| s.contains("v_max")), "{}", side["action"]);
    let back: ObsLayout = serde_json::from_value(side["layout"].clone()).unwrap();
    assert!(back.shield);
}
