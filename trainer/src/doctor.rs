//! `vibe-train doctor`: proves on this host that libtorch trains and that clarabel solves, with
//! numbers a person can compare, so a broken install is found before a night's training.

use std::time::Instant;

use anyhow::{ensure, Result};
use nalgebra::{DMatrix, DVector};
use tch::nn::{self, Module, OptimizerConfig};
use tch::{Device, Kind, Tensor};
pub use vibe_shared::doctor::Check;

/// Runs every check; never panics, each failure becomes a failed line.
pub fn run_checks() -> Vec<Check> {
    vec![Check::run("libtorch (tch)", || Ok(libtorch()?)), Check::run("clarabel", || Ok(clarabel()?))]
}

/// A two-layer network fits a line by Adam on the CPU.
fn libtorch() -> Result<String> {
    let start = Instant::now();
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let root = vs.root();
    let model = nn::seq().add(nn::linear(&root / "a", 1, 8, Default::default())).add_fn(|x| x.relu()).add(nn::linear(
        &root / "b",
        8,
        1,
        Default::default(),
    ));
    let mut opt = nn::Adam::default().build(&vs, 2e-2)?;
    let x = Tensor::linspace(-1.0, 1.0, 32, (Kind::Float, Device::Cpu)).unsqueeze(1);
    let y = &x * 2.0 + 0.5;
    let mut loss = f64::NAN;
    for _ in 0..200 {
        let l = (model.forward(&x) - &y).square().mean(Kind::Float);
        opt.backward_step(&l);
        loss = l.double_value(&[]);
    }
    ensure!(loss < 1e-2, "a tiny network did not learn y = 2x + 0.5 (mse {loss:.4})");
    Ok(format!(
        "{} CPU threads, mse {:.2e} after 200 Adam steps in {:.0} ms",
        tch::get_num_threads(),
        loss,
        start.elapsed().as_secs_f64() * 1e3
    ))
}

/// A bounded least-squares problem with a known answer.
fn clarabel() -> Result<String> {
    let a = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 2.0, 3.0]));
    let b = DVector::from_vec(vec![5.0, -4.0, 0.3]);
    let x =
        vibe_calib::qp::bounded_least_squares(&a, &b, &DVector::from_element(3, -1.0), &DVector::from_element(3, 1.0))?;
    let err = (x - DVector::from_vec(vec![1.0, -1.0, 0.1])).amax();
    ensure!(err < 1e-6, "bounded least squares off by {err}");
    Ok(format!("bounded least squares solved, max error {err:.1e}"))
}
