//! `vibe-train export`: a policy as a self-contained ONNX file (opset 17, written with vibe's own
//! ONNX writer) and a JSON sidecar for simulators.
//!
//! The graph takes `observation` `[batch, length]` (the layout of [`crate::sim::obs`]) and gives
//! `displacement` `[batch, 2]`: the policy's mean `(forward, left)` displacement over one step, in
//! metres. The observation normaliser's statistics are constants inside the graph (frozen at
//! export), so the file needs nothing else. The sidecar holds the observation layout, the
//! action's meaning and motion model, dt, the class it drives, the exit indexing and versions.

use super::net::{values, Policy, Shape};
use crate::sim::obs::{ObsLayout, SimRules};
use crate::sim::routes::Routes;
use anyhow::{Context, Result};
use std::path::Path;
use vibe_shared::onnx::{Attr, Dim, ElemType, GraphBuilder, Model};

/// Name of the graph input.
pub const INPUT: &str = "observation";
/// Name of the graph output.
pub const OUTPUT: &str = "displacement";

fn var(policy: &Policy, name: &str) -> Result<(Vec<i64>, Vec<f32>)> {
    let t = policy.vs.variables().remove(name).with_context(|| format!("the policy has no variable {name}"))?;
    Ok((t.size(), values(&t)))
}

/// The policy as an ONNX model.
pub fn policy_onnx(policy: &Policy, layout: &ObsLayout, meta: &[(&str, &str)]) -> Result<Model> {
    let shape = Shape::of(layout);
    let len = shape.len();
    let mut g = GraphBuilder::new("vibe_policy");
    let x = g.input(INPUT, ElemType::F32, &[Dim::param("batch"), Dim::Fixed(len)]);
    // normalisation, with the statistics frozen
    let (_, mean) = var(policy, "norm.mean")?;
    let (_, var_) = var(policy, "norm.var")?;
    let std: Vec<f32> = var_.iter().map(|v| (v + 1e-8f32).sqrt()).collect();
    let mean = g.initializer_f32("norm_mean", &[len], &mean);
    let std = g.initializer_f32("norm_std", &[len], &std);
    let centred = g.sub(&x, &mean);
    let scaled = g.div(&centred, &std);
    let lo = g.initializer_f32("clip_lo", &[], &[-10.0]);
    let hi = g.initializer_f32("clip_hi", &[], &[10.0]);
    let xn = g.fresh_name("normalised");
    g.node("Clip", &[&scaled, &lo, &hi], &[&xn], Vec::<Attr>::new());
    // the two parts of the observation
    let slice = |g: &mut GraphBuilder, from: i64, to: i64, stem: &str| {
        let starts = g.initializer_i64(&format!("{stem}_starts"), &[1], &[from]);
        let ends = g.initializer_i64(&format!("{stem}_ends"), &[1], &[to]);
        let axes = g.initializer_i64(&format!("{stem}_axes"), &[1], &[1]);
        let out = g.fresh_name(stem);
        g.node("Slice", &[&xn, &starts, &ends, &axes], &[&out], Vec::<Attr>::new());
        out
    };
    let lidar = slice(&mut g, 0, shape.lidar_len, "lidar");
    let tail = slice(&mut g, shape.lidar_len, len, "tail");
    let mut h = g.reshape(&lidar, &[-1, shape.lidar_channels, shape.beams]);
    for conv in ["conv1", "conv2"] {
        let (wd, w) = var(policy, &format!("core.{conv}.weight"))?;
        let (bd, b) = var(policy, &format!("core.{conv}.bias"))?;
        let w = g.initializer_f32(&format!("{conv}_w"), &wd, &w);
        let b = g.initializer_f32(&format!("{conv}_b"), &bd, &b);
        h = g.conv(&h, &w, Some(&b), &[1], &[], &[]);
        h = g.tanh(&h);
    }
    h = g.flatten(&h, 1);
    let dense = |g: &mut GraphBuilder, h: &str, layer: &str, tanh: bool| -> Result<String> {
        let (wd, w) = var(policy, &format!("{layer}.weight"))?;
        let (bd, b) = var(policy, &format!("{layer}.bias"))?;
        let stem = layer.replace('.', "_");
        let w = g.initializer_f32(&format!("{stem}_w"), &wd, &w);
        let b = g.initializer_f32(&format!("{stem}_b"), &bd, &b);
        let out = g.gemm(h, &w, Some(&b), true);
        Ok(if tanh { g.tanh(&out) } else { out })
    };
    let h1 = dense(&mut g, &h, "core.fc1", true)?;
    let cat = g.concat(&[&h1, &tail], 1);
    let h2 = dense(&mut g, &cat, "core.fc2", true)?;
    let out = dense(&mut g, &h2, "head", false)?;
    g.rename(&out, OUTPUT);
    g.output(OUTPUT, ElemType::F32, &[Dim::param("batch"), Dim::Fixed(2)]);
    g.build(17, "vibe-train", meta).map_err(|e| anyhow::anyhow!("building the policy graph: {e}"))
}

/// Where an exported policy came from (the sidecar's `training` key).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Provenance<'a> {
    /// The algorithm's name.
    pub algorithm: &'a str,
    /// The training seed.
    pub seed: u64,
    /// The epochs its weights were trained for.
    pub epochs: usize,
}

/// The sidecar document: the observation layout plus what a simulator needs to drive an agent.
/// `layout` (the layout itself, machine-readable) and `simulator` (the goal and off-road rules)
/// are what `vibe-policy` reads; the rest says the same in words.
pub fn sidecar(layout: &ObsLayout, routes: &Routes, rules: SimRules, from: Provenance) -> serde_json::Value {
    let Provenance { algorithm, seed, epochs } = from;
    let mut v = serde_json::to_value(layout.sidecar()).unwrap_or_default();
    if let Some(o) = v.as_object_mut() {
        o.insert("layout".into(), serde_json::to_value(layout).unwrap_or_default());
        o.insert("simulator".into(), serde_json::to_value(rules).unwrap_or_default());
        if !layout.route_ahead_m.is_empty() {
            o.insert("routes".into(), serde_json::to_value(routes.to_file()).unwrap_or_default());
        }
        o.insert("format".into(), "vibe policy".into());
        o.insert("vibe_version".into(), env!("CARGO_PKG_VERSION").into());
        o.insert("onnx".into(), serde_json::json!({ "opset": 17, "input": INPUT, "output": OUTPUT }));
        o.insert("class".into(), "car (trained on every vehicle track)".into());
        o.insert("units".into(), "metres, seconds, radians; scene frame of the map the policy was trained on".into());
        o.insert(
            "exit_indexing".into(),
            "the one-hot index k is the k-th exit of the scene sorted by id (observation.goal_exit_one_hot.exit_ids)"
                .into(),
        );
        o.insert("training".into(), serde_json::json!({ "algorithm": algorithm, "seed": seed, "epochs": epochs }));
    }
    v
}

/// Write `onnx` and its sidecar (`.json` beside it).
pub fn write(
    policy: &Policy,
    layout: &ObsLayout,
    routes: &Routes,
    rules: SimRules,
    path: &Path,
    from: Provenance,
) -> Result<()> {
    let dt = format!("{}", layout.dt);
    let model = policy_onnx(policy, layout, &[("vibe.algorithm", from.algorithm), ("vibe.dt_s", &dt)])?;
    vibe_shared::output::write_atomic(path, &model.to_bytes())?;
    let side = path.with_extension("json");
    let text = serde_json::to_string_pretty(&sidecar(layout, routes, rules, from))?;
    vibe_shared::output::write_atomic(&side, text.as_bytes())?;
    Ok(())
}
