//! Adam whose state is plain tensors that a checkpoint saves and restores, so that a resumed run
//! continues exactly where it stopped (tch's optimisers do not expose their moments).

use std::path::Path;
use tch::nn::VarStore;
use tch::{Kind, Tensor};

/// Adam over a variable store's trainable variables (visited in name order).
#[derive(Debug)]
pub struct Adam {
    params: Vec<(String, Tensor)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: i64,
    /// Learning rate.
    pub lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

impl Adam {
    /// Adam with the usual betas (0.9, 0.999) over `vs`.
    pub fn new(vs: &VarStore, lr: f64) -> Self {
        let mut params: Vec<(String, Tensor)> = vs.variables().into_iter().filter(|(_, t)| t.requires_grad()).collect();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let m = params.iter().map(|(_, t)| t.zeros_like()).collect();
        let v = params.iter().map(|(_, t)| t.zeros_like()).collect();
        Self { params, m, v, step: 0, lr, beta1: 0.9, beta2: 0.999, eps: 1e-8 }
    }

    /// Clear the gradients.
    pub fn zero_grad(&mut self) {
        for (_, p) in self.params.iter_mut() {
            p.zero_grad();
        }
    }

    /// Scale gradients so that their global norm is at most `max_norm`; returns the norm before.
    pub fn clip_grad_norm(&mut self, max_norm: f64) -> f64 {
        tch::no_grad(|| {
            let mut total = 0.0;
            for (_, p) in &self.params {
                let g = p.grad();
                if g.defined() {
                    total += g.square().sum(Kind::Double).double_value(&[]);
                }
            }
            let norm = total.sqrt();
            if norm > max_norm && norm.is_finite() {
                let scale = max_norm / (norm + 1e-12);
                for (_, p) in &self.params {
                    let mut g = p.grad();
                    if g.defined() {
                        let scaled = &g * scale;
                        g.copy_(&scaled);
                    }
                }
            }
            norm
        })
    }

    /// One Adam step with the current gradients.
    pub fn step(&mut self) {
        self.step += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let c1 = 1.0 - b1.powi(self.step as i32);
        let c2 = 1.0 - b2.powi(self.step as i32);
        tch::no_grad(|| {
            for (i, (_, p)) in self.params.iter_mut().enumerate() {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let m = &self.m[i] * b1 + &g * (1.0 - b1);
                let v = &self.v[i] * b2 + g.square() * (1.0 - b2);
                let update = (&m / c1) / ((&v / c2).sqrt() + self.eps) * self.lr;
                self.m[i].copy_(&m);
                self.v[i].copy_(&v);
                let new = &*p - update;
                p.copy_(&new);
            }
        });
    }

    /// Save the moments and step count.
    pub fn save(&self, path: &Path) -> Result<(), tch::TchError> {
        let mut named: Vec<(String, Tensor)> = Vec::with_capacity(2 * self.params.len() + 1);
        for (i, (name, _)) in self.params.iter().enumerate() {
            named.push((format!("m.{name}"), self.m[i].shallow_clone()));
            named.push((format!("v.{name}"), self.v[i].shallow_clone()));
        }
        named.push(("step".into(), Tensor::from_slice(&[self.step])));
        Tensor::save_multi(&named, path)
    }

    /// Restore what [`save`](Self::save) wrote (the same variables).
    pub fn load(&mut self, path: &Path) -> Result<(), tch::TchError> {
        let loaded: std::collections::HashMap<String, Tensor> = Tensor::load_multi(path)?.into_iter().collect();
        let get =
            |k: &str| loaded.get(k).ok_or_else(|| tch::TchError::FileFormat(format!("{}: no {k}", path.display())));
        tch::no_grad(|| -> Result<(), tch::TchError> {
            for (i, (name, _)) in self.params.iter().enumerate() {
                self.m[i].copy_(get(&format!("m.{name}"))?);
                self.v[i].copy_(get(&format!("v.{name}"))?);
            }
            Ok(())
        })?;
        self.step = get("step")?.int64_value(&[0]);
        Ok(())
    }
}
