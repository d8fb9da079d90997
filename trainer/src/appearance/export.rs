//! The embedder as ONNX (opset 17, vibe's own writer), as the edge runs it through ONNX Runtime.
//!
//! Input `crops`: `uint8 [batch, H, W, 3]` BGR, the bytes of a `.u8` crops file. Output
//! `embedding`: `float32 [batch, D]`, unit length. Graph: Cast → Transpose (NHWC → NCHW) →
//! `/255 − 0.5, /0.25` → (Conv 3×3 + Relu)… → GlobalAveragePool → Flatten → Gemm →
//! LpNormalization (p = 2, axis 1). Metadata: `vibe.kind`, `vibe.family`, `vibe.input_height`,
//! `vibe.input_width`, `vibe.embedding_dim`, `vibe.format_version`, `vibe.trained_on`,
//! `vibe.seed`, and `vibe.max_cosine` (the threshold at 1 % false matches) when one was measured.

use super::net::{conv_name, values_f32, EmbedNet, FC};
use anyhow::{Context, Result};
use vibe_shared::formats::crops::CropFamily;
use vibe_shared::onnx::{Attr, Dim, ElemType, GraphBuilder, Model};

/// Name of the graph input.
pub const INPUT: &str = "crops";
/// Name of the graph output.
pub const OUTPUT: &str = "embedding";
/// The `vibe.format_version` written.
pub const FORMAT_VERSION: &str = "1";
/// The ONNX opset written.
pub const OPSET: i64 = 17;

/// What the metadata says besides the sizes.
#[derive(Debug, Clone)]
pub struct ExportInfo {
    /// The family the model embeds.
    pub family: CropFamily,
    /// Crop height.
    pub height: usize,
    /// Crop width.
    pub width: usize,
    /// The crops directories it was trained on.
    pub trained_on: Vec<String>,
    /// The training seed.
    pub seed: u64,
    /// The cosine-distance threshold at 1 % false matches on held-out pairs (`vibe.max_cosine`,
    /// the tracker's appearance gate); `None` when nothing was held out.
    pub max_cosine: Option<f64>,
}

fn var(net: &EmbedNet, name: &str) -> Result<(Vec<i64>, Vec<f32>)> {
    let t = net.vs.variables().remove(name).with_context(|| format!("the network has no variable {name}"))?;
    Ok((t.size(), values_f32(&t)))
}

/// The network as an ONNX model with the appearance contract's names, types and metadata.
pub fn embedder_onnx(net: &EmbedNet, info: &ExportInfo) -> Result<Model> {
    let (h, w) = (info.height as i64, info.width as i64);
    let d = net.config.embedding_dim;
    let mut g = GraphBuilder::new("vibe_appearance");
    g.doc_string("vibe appearance embedder: uint8 BGR crops [batch, H, W, 3] -> unit-length embeddings [batch, D]");
    let x = g.input(INPUT, ElemType::U8, &[Dim::param("batch"), Dim::Fixed(h), Dim::Fixed(w), Dim::Fixed(3)]);
    let float = g.fresh_name("float");
    g.node("Cast", &[&x], &[&float], vec![Attr::int("to", 1)]);
    let nchw = g.transpose(&float, &[0, 3, 1, 2]);
    let c255 = g.initializer_f32("c255", &[], &[255.0]);
    let half = g.initializer_f32("c_half", &[], &[0.5]);
    let quarter = g.initializer_f32("c_quarter", &[], &[0.25]);
    let unit = g.div(&nchw, &c255);
    let centred = g.sub(&unit, &half);
    let mut t = g.div(&centred, &quarter);
    for s in 0..net.config.widths.len() {
        for k in 0..=net.config.extra_convs {
            let name = conv_name(s, k);
            let (wd, wv) = var(net, &format!("{name}.weight"))?;
            let (bd, bv) = var(net, &format!("{name}.bias"))?;
            let wn = g.initializer_f32(&format!("{name}_w"), &wd, &wv);
            let bn = g.initializer_f32(&format!("{name}_b"), &bd, &bv);
            let stride = if k == 0 { 2 } else { 1 };
            t = g.conv(&t, &wn, Some(&bn), &[3, 3], &[stride, stride], &[1, 1, 1, 1]);
            t = g.relu(&t);
        }
    }
    let pooled = g.global_average_pool(&t);
    let flat = g.flatten(&pooled, 1);
    let (wd, wv) = var(net, &format!("{FC}.weight"))?;
    let (bd, bv) = var(net, &format!("{FC}.bias"))?;
    let wn = g.initializer_f32("fc_w", &wd, &wv);
    let bn = g.initializer_f32("fc_b", &bd, &bv);
    let e = g.gemm(&flat, &wn, Some(&bn), true);
    let out = g.lp_normalization(&e, 1, 2);
    g.rename(&out, OUTPUT);
    g.output(OUTPUT, ElemType::F32, &[Dim::param("batch"), Dim::Fixed(d)]);
    let (hs, ws, ds) = (info.height.to_string(), info.width.to_string(), d.to_string());
    let trained_on = info.trained_on.join(",");
    let seed = info.seed.to_string();
    // the shortest decimal that reads back as the same f32 distance
    let max_cosine = info.max_cosine.map(|t| (t as f32).to_string());
    let mut meta: Vec<(&str, &str)> = vec![
        ("vibe.kind", "appearance"),
        ("vibe.family", info.family.name()),
        ("vibe.input_height", &hs),
        ("vibe.input_width", &ws),
        ("vibe.embedding_dim", &ds),
        ("vibe.format_version", FORMAT_VERSION),
        ("vibe.trained_on", &trained_on),
        ("vibe.seed", &seed),
    ];
    if let Some(t) = &max_cosine {
        meta.push(("vibe.max_cosine", t));
    }
    g.build(OPSET, "vibe-train", &meta).map_err(|e| anyhow::anyhow!("building the appearance graph: {e}"))
}
