//! Training runs on the built-in roundabout's expert traffic: every algorithm trains a few
//! epochs without non-finite losses, and a run stopped at a checkpoint and resumed ends with
//! exactly the weights of an uninterrupted run with the same seed.

use std::path::Path;
use std::sync::Arc;
use tch::Device;
use vibe_trainer::learn::config::{Algorithm, TrainConfig};
use vibe_trainer::learn::train::{train, TrainRequest};
use vibe_trainer::sim::builtin;
use vibe_trainer::sim::expert::{simulate, ExpertConfig};
use vibe_trainer::sim::lidar::LidarConfig;
use vibe_trainer::sim::record::Recording;
use vibe_trainer::sim::world::SceneIndex;

fn small() -> TrainConfig {
    let mut cfg = TrainConfig::default();
    cfg.run.epochs = 4;
    cfg.run.checkpoint_every = 2;
    cfg.run.interactions_per_epoch = 128;
    cfg.run.envs = 4;
    cfg.run.max_expert_pairs = 2000;
    cfg.ppo.minibatch = 64;
    cfg.ps_gail.agents_every = 2;
    cfg.ps_gail.agents_max = 3;
    cfg.horizon_gail.horizon_every = 1;
    cfg
}

fn request(alg: Algorithm, out: &Path) -> TrainRequest {
    let points = simulate(ExpertConfig { seed: 2, duration_s: 90.0, ..ExpertConfig::default() }).unwrap();
    let scene = Arc::new(SceneIndex::new(builtin::scene(), LidarConfig::default()).unwrap());
    let train = Arc::new(
        Recording::with_checks(&points, Default::default(), Some((&scene.grid, scene.offroad_tolerance_m))).unwrap(),
    );
    TrainRequest {
        algorithm: alg,
        seed: 5,
        scene,
        train,
        out: out.to_path_buf(),
        resume: false,
        device: Device::Cpu,
        stop_after: None,
        progress: false,
    }
}

fn weights(p: &vibe_trainer::learn::net::Policy) -> Vec<(String, Vec<f32>)> {
    let mut v: Vec<(String, Vec<f32>)> =
        p.vs.variables().into_iter().map(|(k, t)| (k, vibe_trainer::learn::net::values(&t))).collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[test]
fn every_algorithm_trains_with_finite_losses() {
    let dir = tempfile::tempdir().unwrap();
    for alg in Algorithm::ALL {
        let out = dir.path().join(alg.name());
        let done = train(&small(), &request(alg, &out)).unwrap();
        assert_eq!(done.epochs, 4);
        for m in &done.metrics {
            let vals = [m.bc_mse, m.mean_reward, m.disc_loss, m.policy_loss, m.value_loss, m.entropy];
            assert!(vals.iter().all(|v| v.is_finite()), "{}: non-finite metric in {m:?}", alg.name());
        }
        let lines = std::fs::read_to_string(out.join("metrics.jsonl")).unwrap().lines().count();
        assert_eq!(lines, 4, "{}: one metrics line per epoch", alg.name());
        if alg == Algorithm::HorizonGail {
            let h: Vec<usize> = done.metrics.iter().map(|m| m.horizon).collect();
            assert_eq!(h, vec![1, 2, 3, 4], "the horizon grows by one every horizon_every epochs");
        }
        if alg == Algorithm::PsGail {
            let n: Vec<usize> = done.metrics.iter().map(|m| m.agents).collect();
            assert_eq!(n, vec![1, 1, 2, 2], "the number of agents grows every agents_every epochs");
        }
        assert!(done.metrics.iter().all(|m| m.interactions > 0));
    }
}

#[test]
fn a_resumed_run_ends_with_the_weights_of_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    for alg in [Algorithm::HorizonGail, Algorithm::Bc] {
        let whole = train(&small(), &request(alg, &dir.path().join(format!("{}-whole", alg.name())))).unwrap();
        let out = dir.path().join(format!("{}-split", alg.name()));
        let first = train(&small(), &TrainRequest { stop_after: Some(2), ..request(alg, &out) }).unwrap();
        assert_eq!(first.epochs, 2);
        drop(first);
        let resumed = train(&small(), &TrainRequest { resume: true, ..request(alg, &out) }).unwrap();
        assert_eq!(resumed.epochs, 4);
        let a =
            std::fs::read_to_string(dir.path().join(format!("{}-whole", alg.name())).join("metrics.jsonl")).unwrap();
        let b = std::fs::read_to_string(out.join("metrics.jsonl")).unwrap();
        if weights(&whole.policy) != weights(&resumed.policy) {
            println!("{a}\n----\n{b}");
        }
        assert!(weights(&whole.policy) == weights(&resumed.policy), "{}: resumed weights differ", alg.name());
        let strip = |s: &str| -> Vec<serde_json::Value> {
            s.lines()
                .map(|l| {
                    let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                    for k in ["seconds", "rollout_s", "disc_s", "update_s"] {
                        v.as_object_mut().unwrap().remove(k);
                    }
                    v
                })
                .collect()
        };
        assert_eq!(strip(&a), strip(&b), "{}: the metrics files differ", alg.name());
    }
}

#[test]
fn a_fresh_run_in_a_used_folder_leaves_nothing_of_the_earlier_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bc");
    std::fs::create_dir_all(out.join("snapshots")).unwrap();
    std::fs::create_dir_all(out.join("checkpoint")).unwrap();
    // an earlier run's snapshot at an epoch this run never reaches, and its checkpoint state
    std::fs::write(out.join("snapshots").join("policy_e00150.ot"), b"stale").unwrap();
    std::fs::write(out.join("checkpoint").join("state.json"), b"{}").unwrap();
    train(&small(), &request(Algorithm::Bc, &out)).unwrap();
    let mut snaps: Vec<String> = std::fs::read_dir(out.join("snapshots"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    snaps.sort();
    assert_eq!(snaps, ["policy_e00002.ot", "policy_e00004.ot"]);
    assert_ne!(std::fs::read(out.join("checkpoint").join("state.json")).unwrap(), b"{}");
}
