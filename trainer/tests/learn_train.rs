//! Training runs on the built-in roundabout's expert traffic: every algorithm trains a few
//! epochs without non-finite losses, and a run stopped at a checkpoint and resumed ends with
//! exactly the weights of an uninterrupted run with the same seed.

use std::path::Path;
use std::sync::Arc;
use tch::Device;
use vibe_trainer::learn::config::{Algorithm, TrainConfig};
use vibe_trainer::learn::train::{train, TrainRequest};
use vibe_trainer::sim::lidar::LidarConfig;
use vibe_trainer::sim::record::Recording;
use vibe_trainer::sim::world::SceneIndex;
use vibe_trainer::synth::builtin;
use vibe_trainer::synth::expert::{simulate, ExpertConfig};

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
        init_from: None,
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

#[test]
fn a_gail_variant_can_start_from_a_bc_run_and_refuses_another_layout() {
    let dir = tempfile::tempdir().unwrap();
    let bc_out = dir.path().join("bc");
    let bc = train(&small(), &request(Algorithm::Bc, &bc_out)).unwrap();
    // no adversarial epoch: what the GAIL run holds is what it loaded, and its own BC pretraining
    // (configured, and weight-changing) did not run
    let mut cfg = small();
    cfg.run.epochs = 0;
    assert!(cfg.ppo.bc_pretrain_epochs > 0);
    let out = dir.path().join("gail");
    let init = TrainRequest { init_from: Some(bc_out.clone()), ..request(Algorithm::Gail, &out) };
    let gail = train(&cfg, &init).unwrap();
    assert!(weights(&gail.policy) == weights(&bc.policy), "the GAIL run did not start from the BC run's weights");
    // without --init-from the same run pretrains and ends elsewhere
    let fresh = train(&cfg, &request(Algorithm::Gail, &dir.path().join("gail-fresh"))).unwrap();
    assert!(weights(&fresh.policy) != weights(&bc.policy));

    // a run from another layout is refused, naming the file
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    for f in ["policy.ot", "routes.json"] {
        std::fs::copy(bc_out.join(f), other.join(f)).unwrap();
    }
    let layout = std::fs::read_to_string(bc_out.join("layout.json")).unwrap();
    std::fs::write(other.join("layout.json"), layout.replacen("\"stack\": 4", "\"stack\": 3", 1)).unwrap();
    assert_ne!(std::fs::read_to_string(other.join("layout.json")).unwrap(), layout, "the test's edit missed");
    let req = TrainRequest { init_from: Some(other.clone()), ..request(Algorithm::Gail, &dir.path().join("g2")) };
    let e = format!("{:#}", train(&cfg, &req).unwrap_err());
    assert!(e.contains("layout.json") && e.contains("another observation layout"), "{e}");
    // and a folder that is no run
    let req = TrainRequest {
        init_from: Some(dir.path().join("nothing")),
        ..request(Algorithm::Gail, &dir.path().join("g3"))
    };
    let e = format!("{:#}", train(&cfg, &req).unwrap_err());
    assert!(e.contains("is ") && e.contains("a training run"), "{e}");
}
