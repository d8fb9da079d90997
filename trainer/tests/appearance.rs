//! The appearance trainer on seeded synthetic identities: pair sampling, the AUC statistic,
//! reproducible training, a real gain over the untrained network, and the exported ONNX contract.

use vibe_shared::formats::crops::CropFamily;
use vibe_shared::onnx::proto::tensor_proto::DataType;
use vibe_shared::onnx::proto::tensor_shape_proto::dimension::Value as DimValue;
use vibe_shared::onnx::proto::{type_proto, ValueInfoProto};
use vibe_shared::rng::SplitMix64;
use vibe_trainer::appearance::data::FamilyCrops;
use vibe_trainer::appearance::export::{embedder_onnx, ExportInfo, INPUT, OUTPUT};
use vibe_trainer::appearance::net::{EmbedConfig, EmbedNet};
use vibe_trainer::appearance::pairs::{tracklets, Augment, PairRule, PairSampler};
use vibe_trainer::appearance::synthetic::{generate, SyntheticSpec};
use vibe_trainer::appearance::train::{evaluate, train, Labels, TrainConfig};
use vibe_trainer::appearance::verification::{auc, roc, threshold_at};

fn small_config(steps: usize, seed: u64) -> TrainConfig {
    TrainConfig { steps, batch: 32, seed, log_every: 10, ..TrainConfig::default() }
}

#[test]
fn auc_matches_a_hand_computed_example_with_ties() {
    // distances: smaller = more alike. Per (positive, negative) pair, a win when the positive is
    // closer, a half for a tie:
    //   0.10 beats 0.80, 0.40, 0.20              -> 3
    //   0.40 beats 0.80, ties 0.40, loses to 0.20 -> 1.5
    //   0.35 beats 0.80, 0.40, loses to 0.20      -> 2
    // AUC = 6.5 / 9
    let pos = [0.10f32, 0.40, 0.35];
    let neg = [0.80f32, 0.40, 0.20];
    let a = auc(&pos, &neg).unwrap();
    assert!((a - 6.5 / 9.0).abs() < 1e-12, "AUC {a}");
    // perfectly separated and perfectly inverted
    assert_eq!(auc(&[0.1, 0.2], &[0.3, 0.4]), Some(1.0));
    assert_eq!(auc(&[0.3, 0.4], &[0.1, 0.2]), Some(0.0));
    assert_eq!(auc(&[0.5], &[0.5]), Some(0.5));
    assert_eq!(auc(&[], &[0.5]), None);
    // ROC: the area under its steps equals the statistic (trapezoids count ties as halves)
    let curve = roc(&pos, &neg);
    let area: f64 = curve.windows(2).map(|w| (w[1].0 - w[0].0) * (w[1].1 + w[0].1) / 2.0).sum();
    assert!((area - 6.5 / 9.0).abs() < 1e-12, "ROC area {area}");
    assert_eq!(curve.first(), Some(&(0.0, 0.0)));
    assert_eq!(curve.last(), Some(&(1.0, 1.0)));
}

#[test]
fn threshold_is_the_largest_distance_within_the_false_match_budget() {
    let pos = [0.10f32, 0.40, 0.35];
    let neg = [0.80f32, 0.40, 0.20];
    // accepting d <= 0.35 takes one negative (0.20) of three; d <= 0.40 would take two
    let (t, fmr, tmr) = threshold_at(&pos, &neg, 0.34).unwrap();
    assert_eq!((t, fmr, tmr), (f64::from(0.35f32), 1.0 / 3.0, 2.0 / 3.0));
    // no false match at all: only below the closest negative
    let (t, fmr, tmr) = threshold_at(&pos, &neg, 0.0).unwrap();
    assert_eq!((t, fmr, tmr), (f64::from(0.10f32), 0.0, 1.0 / 3.0));
    // a tie between a positive and a negative at the threshold is accepted or rejected together
    let (t, _, tmr) = threshold_at(&[0.2, 0.5], &[0.5, 0.9], 0.25).unwrap();
    assert_eq!((t, tmr), (f64::from(0.2f32), 0.5));
}

fn synthetic() -> FamilyCrops {
    generate(&SyntheticSpec { identities: 10, frames: 150, seed: 3, ..SyntheticSpec::default() })
}

#[test]
fn pairs_obey_the_tracklets_the_gap_and_the_set() {
    let mut crops = synthetic();
    crops.check().unwrap();
    // two tracklets far apart in time, so that the gap rule has work to do
    let spans: std::collections::HashMap<u32, (u32, u32)> =
        tracklets(&crops).into_iter().map(|t| (t.id, t.span)).collect();
    for rule in [PairRule { negative_gap: 40, co_occurring: true }, PairRule { negative_gap: 40, co_occurring: false }]
    {
        let other = crops.filter_frames(|f| f <= 60);
        let sampler = PairSampler::new(&[&crops, &other], rule);
        assert!(sampler.can_sample());
        let mut rng = SplitMix64::new(9);
        let (mut far, mut overlapping) = (0, 0);
        for _ in 0..50 {
            for p in sampler.batch(16, &mut rng) {
                let set = if p.set == 0 { &crops } else { &other };
                let (a, b) = (set.info[p.a], set.info[p.b]);
                if p.positive {
                    assert_ne!(p.a, p.b, "a positive pairs two different crops");
                    assert_eq!(a.tracklet, b.tracklet);
                } else {
                    assert_ne!(a.tracklet, b.tracklet);
                    let (sa, sb) = (spans[&a.tracklet], spans[&b.tracklet]);
                    let gap = i64::from(sa.0.max(sb.0)) - i64::from(sa.1.min(sb.1));
                    if gap <= 0 {
                        overlapping += 1;
                        assert!(rule.co_occurring, "overlapping tracklets paired with co_occurring off");
                    } else {
                        far += 1;
                        assert!(gap >= 40, "negative tracklets only {gap} frames apart");
                    }
                }
            }
        }
        assert!(far > 0, "no negative from the gap rule was drawn");
        assert_eq!(overlapping > 0, rule.co_occurring);
    }
    // a batch is half positive, half negative
    let sampler = PairSampler::new(&[&crops], PairRule::default());
    let b = sampler.batch(8, &mut SplitMix64::new(1));
    assert_eq!(b.iter().filter(|p| p.positive).count(), 8);
    assert_eq!(b.len(), 16);
    // families are never mixed in one training run
    let mut vehicles = crops.filter_frames(|_| true);
    vehicles.family = CropFamily::Vehicle;
    let err = train(&[&crops, &vehicles], &small_config(1, 1), |_, _| {}).unwrap_err();
    assert!(err.to_string().contains("vehicle"), "{err}");
    // and a set with no possible negative is refused with a reason
    crops.info.iter_mut().for_each(|i| i.tracklet = 7);
    let err = train(&[&crops], &small_config(1, 1), |_, _| {}).unwrap_err();
    assert!(err.to_string().contains("negatives"), "{err}");
}

#[test]
fn augmentation_is_seeded_and_none_is_the_identity() {
    let crops = synthetic();
    let (h, w) = (crops.height, crops.width);
    let src = crops.crop(0);
    let mut out = vec![0u8; src.len()];
    Augment::NONE.apply(src, &mut out, h, w, &mut SplitMix64::new(1));
    assert_eq!(out, src);
    let mut a = vec![0u8; src.len()];
    let mut b = vec![0u8; src.len()];
    Augment::default().apply(src, &mut a, h, w, &mut SplitMix64::new(5));
    Augment::default().apply(src, &mut b, h, w, &mut SplitMix64::new(5));
    assert_eq!(a, b);
    // erasing alone changes one rectangle of at most 40 % of the crop
    let erase = Augment { erase: 1.0, ..Augment::NONE };
    erase.apply(src, &mut out, h, w, &mut SplitMix64::new(2));
    let changed: Vec<usize> = (0..h * w).filter(|&p| out[p * 3..p * 3 + 3] != src[p * 3..p * 3 + 3]).collect();
    assert!(
        !changed.is_empty() && changed.len() as f64 <= 0.4 * (h * w) as f64 + 2.0 * (h + w) as f64,
        "{} pixels changed",
        changed.len()
    );
    let (ys, xs): (Vec<usize>, Vec<usize>) = changed.iter().map(|p| (p / w, p % w)).unzip();
    let bbox = (ys.iter().max().unwrap() - ys.iter().min().unwrap() + 1)
        * (xs.iter().max().unwrap() - xs.iter().min().unwrap() + 1);
    assert!(bbox as f64 <= 0.4 * (h * w) as f64 + 2.0 * (h + w) as f64, "changes spread over {bbox} pixels");
    // a flip alone mirrors each row
    let flip = Augment { flip: 1.0, ..Augment::NONE };
    flip.apply(src, &mut out, h, w, &mut SplitMix64::new(1));
    for y in 0..h {
        for x in 0..w {
            let (o, i) = ((y * w + x) * 3, (y * w + (w - 1 - x)) * 3);
            assert_eq!(out[o..o + 3], src[i..i + 3]);
        }
    }
}

fn weights(net: &EmbedNet) -> Vec<(String, Vec<f32>)> {
    let mut v: Vec<_> =
        net.vs.variables().into_iter().map(|(k, t)| (k, vibe_trainer::appearance::net::values_f32(&t))).collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[test]
fn the_same_seed_trains_the_same_weights() {
    let (train_part, _) = synthetic().split(0.2);
    let a = train(&[&train_part], &small_config(15, 4), |_, _| {}).unwrap();
    let b = train(&[&train_part], &small_config(15, 4), |_, _| {}).unwrap();
    let c = train(&[&train_part], &small_config(15, 5), |_, _| {}).unwrap();
    assert_eq!(weights(&a.net), weights(&b.net));
    assert_ne!(weights(&a.net), weights(&c.net));
    assert_ne!(weights(&a.net), weights(&a.untrained), "training changed nothing");
    assert_eq!(weights(&a.untrained), weights(&b.untrained));
    let la: Vec<f64> = a.log.iter().map(|l| l.loss).collect();
    let lb: Vec<f64> = b.log.iter().map(|l| l.loss).collect();
    assert_eq!(la, lb);
}

#[test]
fn training_beats_the_untrained_network_and_the_histogram_on_held_out_identities() {
    let crops = synthetic();
    let (train_part, held_out) = crops.split(0.2);
    assert!(held_out.info.iter().all(|i| i.frame > 120) && train_part.info.iter().all(|i| i.frame <= 120));
    let t = train(&[&train_part], &small_config(250, 2), |_, _| {}).unwrap();
    let first = t.log.first().unwrap().loss;
    let last = t.log.last().unwrap().loss;
    assert!(last < 0.5 * first, "loss {first} -> {last}");
    let e = evaluate(&held_out, "held-out", &t, PairRule::default(), 10_000, 1);
    assert_eq!(e.labels, Labels::GtId);
    assert_eq!(e.crops, held_out.len());
    let trained = e.trained.verification.unwrap();
    let untrained = e.untrained.verification.unwrap();
    let histogram = e.histogram.verification.unwrap();
    println!(
        "held-out AUC: trained {:.3}, untrained {:.3}, histogram {:.3}",
        trained.auc, untrained.auc, histogram.auc
    );
    println!(
        "TMR at 1 % FMR: trained {:.3} (t = {:.3}), untrained {:.3}, histogram {:.3}",
        trained.tmr, trained.threshold, untrained.tmr, histogram.tmr
    );
    assert!(trained.auc > 0.95, "trained AUC {}", trained.auc);
    assert!(trained.auc > untrained.auc + 0.1, "trained {} vs untrained {}", trained.auc, untrained.auc);
    assert!(trained.auc > histogram.auc + 0.1, "trained {} vs histogram {}", trained.auc, histogram.auc);
    assert!(trained.fmr <= 0.01);
}

fn tensor_type(v: &ValueInfoProto) -> (i32, Vec<String>) {
    let Some(type_proto::Value::TensorType(t)) = v.r#type.as_ref().and_then(|t| t.value.clone()) else {
        panic!("{} is not a tensor", v.name)
    };
    let dims = t
        .shape
        .map(|s| {
            s.dim
                .iter()
                .map(|d| match &d.value {
                    Some(DimValue::DimValue(n)) => n.to_string(),
                    Some(DimValue::DimParam(p)) => p.clone(),
                    None => "?".into(),
                })
                .collect()
        })
        .unwrap_or_default();
    (t.elem_type, dims)
}

#[test]
fn the_exported_graph_follows_the_contract() {
    let cfg = EmbedConfig::default();
    let net = EmbedNet::new(&cfg, 3);
    let info = ExportInfo {
        family: CropFamily::Person,
        height: 128,
        width: 64,
        trained_on: vec!["/tmp/a".into(), "/tmp/b".into()],
        seed: 3,
        max_cosine: Some(f64::from(0.3125f32)),
    };
    let model = embedder_onnx(&net, &info).unwrap();
    model.validate().unwrap();
    let again = vibe_shared::onnx::Model::from_bytes(&model.to_bytes()).unwrap();
    again.validate().unwrap();
    assert_eq!(again.opset(), Some(17));
    let g = again.proto().graph.as_ref().unwrap();
    assert_eq!(g.input.len(), 1);
    assert_eq!(g.output.len(), 1);
    assert_eq!(g.input[0].name, INPUT);
    assert_eq!(g.output[0].name, OUTPUT);
    assert_eq!(
        tensor_type(&g.input[0]),
        (DataType::Uint8 as i32, vec!["batch".into(), "128".into(), "64".into(), "3".into()])
    );
    assert_eq!(tensor_type(&g.output[0]), (DataType::Float as i32, vec!["batch".into(), "128".into()]));
    let ops: Vec<&str> = g.node.iter().map(|n| n.op_type.as_str()).collect();
    assert_eq!(ops.first(), Some(&"Cast"));
    assert_eq!(ops.last(), Some(&"LpNormalization"));
    assert_eq!(ops.iter().filter(|o| **o == "Conv").count(), 8);
    for (k, v) in [
        ("vibe.kind", "appearance"),
        ("vibe.family", "person"),
        ("vibe.input_height", "128"),
        ("vibe.input_width", "64"),
        ("vibe.embedding_dim", "128"),
        ("vibe.format_version", "1"),
        ("vibe.trained_on", "/tmp/a,/tmp/b"),
        ("vibe.seed", "3"),
        ("vibe.max_cosine", "0.3125"),
    ] {
        assert_eq!(again.metadata(k), Some(v), "metadata {k}");
    }
    // the vehicle family: 64 × 128
    let vehicle = ExportInfo { family: CropFamily::Vehicle, height: 64, width: 128, max_cosine: None, ..info };
    let m = embedder_onnx(&net, &vehicle).unwrap();
    let g = m.proto().graph.as_ref().unwrap();
    assert_eq!(tensor_type(&g.input[0]).1, vec!["batch", "64", "128", "3"]);
    assert_eq!(m.metadata("vibe.family"), Some("vehicle"));
    assert_eq!(m.metadata("vibe.max_cosine"), None, "no threshold measured, none written");
}

#[test]
fn the_network_gives_unit_vectors_and_its_cost_is_documented() {
    let cfg = EmbedConfig::default();
    // the module docs' table: 26.85 M multiply-accumulates for 128 × 64 and for 64 × 128
    assert_eq!(cfg.macs(128, 64), cfg.macs(64, 128));
    assert_eq!(cfg.macs(128, 64), 884_736 + 4_718_592 + 3 * (2_359_296 + 4_718_592) + 128 * 128);
    let net = EmbedNet::new(&cfg, 1);
    let count: i64 = net.vs.variables().values().map(|t| t.numel() as i64).sum();
    assert_eq!(count as u64, cfg.parameters());
    let crops = synthetic();
    let e = net.embed_bytes(&crops.pixels[..5 * crops.crop_bytes()], crops.height, crops.width, 2);
    assert_eq!(e.len(), 5 * 128);
    for row in e.chunks(128) {
        let n: f32 = row.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-5);
    }
}

#[test]
fn the_command_trains_exports_and_reports() {
    let (h, w) = (CropFamily::Person.height(), CropFamily::Person.width());
    let spec = SyntheticSpec { identities: 6, frames: 60, height: h, width: w, seed: 8, ..SyntheticSpec::default() };
    let dir = tempfile::tempdir().unwrap();
    let (a, b, out) = (dir.path().join("a"), dir.path().join("b"), dir.path().join("out"));
    vibe_trainer::appearance::synthetic::write_dir(&generate(&spec), &a, 25.0).unwrap();
    let other = generate(&SyntheticSpec { seed: 9, ..spec });
    let mut no_gt = other.clone();
    no_gt.info.iter_mut().for_each(|i| i.gt_id = None);
    vibe_trainer::appearance::synthetic::write_dir(&no_gt, &b, 25.0).unwrap();
    let bin = env!("CARGO_BIN_EXE_vibe-train");
    let run = std::process::Command::new(bin)
        .args(["appearance", "--quiet", "--steps", "6", "--batch", "8", "--seed", "2"])
        .arg("--crops")
        .arg(&a)
        .arg("--eval-crops")
        .arg(&b)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    for f in ["person.onnx", "appearance.json", "report.md", "metrics.jsonl", "roc.png"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("appearance.json")).unwrap()).unwrap();
    let fam = &doc["families"][0];
    assert_eq!(fam["family"], "person");
    assert_eq!(fam["file"], "person.onnx");
    assert_eq!(fam["steps"], 6);
    let evals = fam["evaluations"].as_array().unwrap();
    assert_eq!(evals.len(), 2);
    assert_eq!(evals[0]["part"], "held-out");
    assert_eq!(evals[0]["labels"], "gt_id");
    // held out: frames after 48 of 60
    assert!(evals[0]["frames"][0].as_u64().unwrap() > 48);
    assert_eq!(evals[1]["part"], "all");
    assert_eq!(evals[1]["labels"], "tracklet");
    assert_eq!(evals[1]["frames"][0], 1);
    let threshold = fam["max_cosine"].as_f64().unwrap();
    assert_eq!(fam["threshold_at_1pct_false_matches"].as_f64().unwrap() as f32, threshold as f32);
    let model = vibe_shared::onnx::Model::from_bytes(&std::fs::read(out.join("person.onnx")).unwrap()).unwrap();
    let written: f32 = model.metadata("vibe.max_cosine").unwrap().parse().unwrap();
    assert_eq!(written, threshold as f32);
    assert_eq!(model.metadata("vibe.trained_on"), Some(a.display().to_string().as_str()));
    let lines = std::fs::read_to_string(out.join("metrics.jsonl")).unwrap();
    let last: serde_json::Value = serde_json::from_str(lines.lines().last().unwrap()).unwrap();
    assert_eq!((last["step"].as_u64(), last["family"].as_str()), (Some(6), Some("person")));

    // a broken crops directory: one clear line naming the file
    std::fs::write(a.join("crops.csv"), "family,index\n").unwrap();
    let run = std::process::Command::new(bin)
        .args(["appearance", "--quiet"])
        .arg("--crops")
        .arg(&a)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("crops.csv"), "{err}");
}

#[test]
fn the_negative_rule_at_its_edges() {
    let rule = PairRule { negative_gap: 50, co_occurring: true };
    // sharing frame 10: seen together, so different road users
    assert!(rule.is_negative((1, 10), (10, 20)));
    assert!(rule.is_negative((5, 8), (1, 100)));
    // one frame apart: what a broken track looks like, never paired
    assert!(!rule.is_negative((1, 10), (11, 20)));
    assert!(!rule.is_negative((1, 10), (59, 70)));
    // exactly the gap, either order
    assert!(rule.is_negative((1, 10), (60, 70)));
    assert!(rule.is_negative((60, 70), (1, 10)));
    let gap_only = PairRule { co_occurring: false, ..rule };
    assert!(!gap_only.is_negative((1, 10), (10, 20)));
    assert!(gap_only.is_negative((1, 10), (60, 70)));
}
