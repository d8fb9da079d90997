//! libtorch through tch: a tiny network learns a known function, is saved, reloaded, and gives the
//! same outputs bit for bit.

use tch::nn::{self, Module, OptimizerConfig};
use tch::{Device, Kind, Tensor};

fn net(vs: &nn::Path) -> impl Module {
    nn::seq().add(nn::linear(vs / "l1", 2, 16, Default::default())).add_fn(|x| x.tanh()).add(nn::linear(
        vs / "l2",
        16,
        1,
        Default::default(),
    ))
}

#[test]
fn tiny_network_trains_saves_and_reloads() {
    tch::manual_seed(7);
    let vs = nn::VarStore::new(Device::Cpu);
    let model = net(&vs.root());
    let mut opt = nn::Adam::default().build(&vs, 1e-2).expect("optimizer");

    // Target: y = 0.5 x0 − 0.3 x1 + 0.1, on a fixed grid of inputs.
    let xs = Tensor::linspace(-1.0, 1.0, 64, (Kind::Float, Device::Cpu));
    let x = Tensor::stack(&[xs.shallow_clone(), xs.flip([0]) * 0.7], 1);
    let y = (x.select(1, 0) * 0.5 - x.select(1, 1) * 0.3 + 0.1).unsqueeze(1);

    let loss_of = |m: &dyn Module| (m.forward(&x) - &y).square().mean(Kind::Float).double_value(&[]);
    let initial = loss_of(&model);
    for _ in 0..300 {
        let loss = (model.forward(&x) - &y).square().mean(Kind::Float);
        opt.backward_step(&loss);
    }
    let trained = loss_of(&model);
    assert!(trained < 1e-3, "loss after training {trained} (initial {initial})");
    assert!(trained < initial / 10.0);

    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("tiny.safetensors");
    vs.save(&file).expect("save");

    let mut vs2 = nn::VarStore::new(Device::Cpu);
    let model2 = net(&vs2.root());
    vs2.load(&file).expect("load");
    let a = model.forward(&x);
    let b = model2.forward(&x);
    assert_eq!(a.size(), vec![64, 1]);
    let max_diff = (a - b).abs().max().double_value(&[]);
    assert_eq!(max_diff, 0.0, "reloaded network differs");
}
