//! Across the trainer and the edge: a network trained with libtorch (tch) is exported through
//! vibe's ONNX writer and run by ONNX Runtime, giving the same outputs — the path every policy and
//! appearance model will take from `vibe-train` to a simulator or to `vibe-edge`.

use tch::nn::{self, Module, OptimizerConfig};
use tch::{Device, Kind, Tensor};
use vibe_edge::runtime::{run_single_f32, session_from_bytes};
use vibe_shared::onnx::{Dim, ElemType, GraphBuilder};

fn weights(vs: &nn::VarStore, name: &str) -> (Vec<i64>, Vec<f32>) {
    let t = vs.variables().remove(name).unwrap_or_else(|| panic!("no variable {name}"));
    let size = t.size();
    let flat = t.flatten(0, -1).to_kind(Kind::Float);
    (size, Vec::<f32>::try_from(&flat).expect("f32 weights"))
}

#[test]
fn trained_network_exports_and_runs_the_same_in_ort() {
    tch::manual_seed(11);
    let vs = nn::VarStore::new(Device::Cpu);
    let root = vs.root();
    let model = nn::seq()
        .add(nn::linear(&root / "fc1", 5, 12, Default::default()))
        .add_fn(|x| x.tanh())
        .add(nn::linear(&root / "fc2", 12, 2, Default::default()));
    let mut opt = nn::Adam::default().build(&vs, 1e-2).unwrap();
    let x = Tensor::randn([128, 5], (Kind::Float, Device::Cpu));
    let y = Tensor::stack(&[x.select(1, 0) - x.select(1, 3), x.select(1, 2).tanh()], 1);
    for _ in 0..150 {
        let loss = (model.forward(&x) - &y).square().mean(Kind::Float);
        opt.backward_step(&loss);
    }

    // Export: Gemm(x, W1ᵀ) + b1 → Tanh → Gemm(., W2ᵀ) + b2, with tch's weights as initialisers.
    let mut g = GraphBuilder::new("tiny_policy");
    let input = g.input("obs", ElemType::F32, &[Dim::param("batch"), Dim::Fixed(5)]);
    let mut h = input;
    for (i, layer) in ["fc1", "fc2"].iter().enumerate() {
        let (wd, w) = weights(&vs, &format!("{layer}.weight"));
        let (bd, b) = weights(&vs, &format!("{layer}.bias"));
        let w = g.initializer_f32(&format!("{layer}_w"), &wd, &w);
        let b = g.initializer_f32(&format!("{layer}_b"), &bd, &b);
        h = g.gemm(&h, &w, Some(&b), true);
        if i == 0 {
            h = g.tanh(&h);
        }
    }
    g.rename(&h, "action");
    g.output("action", ElemType::F32, &[Dim::param("batch"), Dim::Fixed(2)]);
    let onnx = g.build(17, "vibe-tests", &[("dt", "0.0667")]).expect("valid model");

    let probe = Tensor::randn([7, 5], (Kind::Float, Device::Cpu));
    let want = Vec::<f32>::try_from(&model.forward(&probe).flatten(0, -1)).unwrap();
    let probe_data = Vec::<f32>::try_from(&probe.flatten(0, -1)).unwrap();
    let mut session = session_from_bytes(&onnx.to_bytes(), 1).expect("ort session");
    let (shape, got) = run_single_f32(&mut session, &[7, 5], &probe_data).expect("run");
    assert_eq!(shape, vec![7, 2]);
    let max_diff = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(max_diff < 1e-5, "ort and tch disagree by {max_diff}");
}
