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
    let mut out = dense(&mut g, &h2, "head", false)?;
    if let Some(s) = crate::sim::shield::Shield::of(layout) {
        out = shield_nodes(&mut g, &x, &out, &s);
    }
    g.rename(&out, OUTPUT);
    g.output(OUTPUT, ElemType::F32, &[Dim::param("batch"), Dim::Fixed(2)]);
    g.build(17, "vibe-train", meta).map_err(|e| anyhow::anyhow!("building the policy graph: {e}"))
}

/// The shield ([`crate::sim::shield::Shield::apply`]) on the network's output `out` `[batch, 2]`
/// from the raw observation `x`, in f32.
fn shield_nodes(g: &mut GraphBuilder, x: &str, out: &str, s: &crate::sim::shield::Shield) -> String {
    use crate::sim::shield::{BRAKE_MPS2, MIN_FORWARD_M, SOON_OFFSET, STANDSTILL_M};
    let column = |g: &mut GraphBuilder, t: &str, i: usize, stem: &str| {
        let starts = g.initializer_i64(&format!("{stem}_starts"), &[1], &[i as i64]);
        let ends = g.initializer_i64(&format!("{stem}_ends"), &[1], &[i as i64 + 1]);
        let axes = g.initializer_i64(&format!("{stem}_axes"), &[1], &[1]);
        let col = g.fresh_name(stem);
        g.node("Slice", &[t, &starts, &ends, &axes], &[&col], Vec::<Attr>::new());
        col
    };
    let constant = |g: &mut GraphBuilder, stem: &str, v: f64| g.initializer_f32(stem, &[], &[v as f32]);
    let op = |g: &mut GraphBuilder, kind: &str, inputs: &[&str], stem: &str| {
        let o = g.fresh_name(stem);
        g.node(kind, inputs, &[&o], Vec::<Attr>::new());
        o
    };
    let range = constant(g, "shield_range", s.range_m);
    let standstill = constant(g, "shield_standstill", STANDSTILL_M);
    let twice_brake = constant(g, "shield_twice_brake", 2.0 * BRAKE_MPS2);
    let dt = constant(g, "shield_dt", s.dt);
    let floor = constant(g, "shield_min_forward", MIN_FORWARD_M);
    let one = constant(g, "shield_one", 1.0);
    // a speed no limit reaches: a gap of 1 (nothing there) limits nothing
    let free = constant(g, "shield_free", 1e9);
    // 2 · BRAKE · max(0, gap · range − STANDSTILL), and whether that gap holds a road user
    let braking = |g: &mut GraphBuilder, gap: &str| {
        let metres = g.mul(gap, &range);
        let room = g.sub(&metres, &standstill);
        let room = g.relu(&room);
        let there = op(g, "Less", &[gap, &one], "shield_there");
        (g.mul(&room, &twice_brake), there)
    };
    let speed = column(g, x, s.speed, "shield_speed");
    let gap = column(g, x, s.gap, "shield_gap");
    let rel = column(g, x, s.gap + 1, "shield_rel");
    let lead = g.add(&speed, &rel);
    let lead = g.relu(&lead);
    let lead2 = g.mul(&lead, &lead);
    let (brake, there) = braking(g, &gap);
    let v2 = g.add(&lead2, &brake);
    let v = op(g, "Sqrt", &[&v2], "shield_v");
    let mut v = op(g, "Where", &[&there, &v, &free], "shield_v_now");
    for k in 0..s.soon {
        let soon = column(g, x, s.gap + SOON_OFFSET + k, &format!("shield_soon{k}"));
        let (brake, there) = braking(g, &soon);
        let vk = op(g, "Sqrt", &[&brake], "shield_v_soon");
        let vk = op(g, "Where", &[&there, &vk, &free], "shield_v_soon_or_free");
        v = op(g, "Min", &[&v, &vk], "shield_v_least");
    }
    let forward = column(g, out, 0, "shield_forward");
    let most = g.mul(&v, &dt);
    let den = op(g, "Max", &[&forward, &floor], "shield_den");
    let ratio = g.div(&most, &den);
    let k = op(g, "Min", &[&ratio, &one], "shield_k");
    let forth = op(g, "Greater", &[&forward, &floor], "shield_forth");
    let k_or_one = op(g, "Where", &[&forth, &k, &one], "shield_scale");
    g.mul(out, &k_or_one)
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
