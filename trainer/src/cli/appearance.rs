//! `vibe-train appearance`: one embedder per class family from crops directories, exported as
//! ONNX, with held-out and cross-sequence verification numbers, a loss log and ROC curves.

use crate::appearance::data::{read_dir, FamilyCrops};
use crate::appearance::export::{embedder_onnx, ExportInfo};
use crate::appearance::net::EmbedConfig;
use crate::appearance::pairs::{Augment, PairRule, DEFAULT_NEGATIVE_GAP};
use crate::appearance::train::{evaluate, train, Evaluation, Scored, TrainConfig, Trained, DEFAULT_MARGIN, TARGET_FMR};
use crate::appearance::verification::verify;
use crate::report::plot::{draw_curves, Band};
use anyhow::{bail, Context, Result};
use plotters::style::RGBColor;
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use vibe_shared::formats::crops::CropFamily;

/// Which families to train.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum FamilyChoice {
    /// Pedestrians and two-wheelers (and unclassified detections).
    Person,
    /// Cars, buses, trucks.
    Vehicle,
    /// Every family with crops.
    All,
}

impl FamilyChoice {
    fn admits(self, f: CropFamily) -> bool {
        match self {
            Self::All => true,
            Self::Person => f == CropFamily::Person,
            Self::Vehicle => f == CropFamily::Vehicle,
        }
    }
}

/// Train appearance embedders from crops directories (`vibe-edge crops`).
#[derive(clap::Args, Debug, Clone)]
pub struct AppearanceArgs {
    /// A crops directory to train on (repeat for several sequences of the scene); its last
    /// --holdout of frames is held out for verification.
    #[arg(long, required = true)]
    pub crops: Vec<PathBuf>,
    /// Output folder: `<family>.onnx`, appearance.json, report.md, metrics.jsonl, roc.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Another sequence's crops directory, scored on all of its frames (cross-sequence check).
    #[arg(long)]
    pub eval_crops: Vec<PathBuf>,
    /// Optimiser steps per family.
    #[arg(long, default_value_t = 600)]
    pub steps: usize,
    /// Pairs per step (half positive, half negative).
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Seed of the weights, pair sampling, augmentation and evaluation subsampling.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Which families to train.
    #[arg(long, value_enum, default_value = "all")]
    pub family: FamilyChoice,
    /// Two tracklets at least this many frames apart are negatives (shorter gaps look like one
    /// road user's broken track and are never paired).
    #[arg(long, default_value_t = DEFAULT_NEGATIVE_GAP)]
    pub negative_gap: u32,
    /// Do not use tracklets seen at the same time as negatives (only the gap rule).
    #[arg(long)]
    pub gap_only: bool,
    /// Contrastive margin on the cosine distance.
    #[arg(long, default_value_t = DEFAULT_MARGIN)]
    pub margin: f64,
    /// Share of each sequence's frames (the last ones) held out for verification.
    #[arg(long, default_value_t = 0.2)]
    pub holdout: f64,
    /// Adam's learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub learning_rate: f64,
    /// Embedding length D.
    #[arg(long, default_value_t = 128)]
    pub embedding_dim: i64,
    /// Channels of the network's stages, comma-separated (each stage halves height and width).
    #[arg(long, value_delimiter = ',', default_value = "16,32,64,128")]
    pub widths: Vec<i64>,
    /// Stride-1 3×3 convolutions after each stage's stride-2 one.
    #[arg(long, default_value_t = 1)]
    pub extra_convs: usize,
    /// At most this many crops per evaluation set (a seeded subset; all pairs among them).
    #[arg(long, default_value_t = 3000)]
    pub eval_max_crops: usize,
    /// Probability of random erasing in the augmentation (0: off).
    #[arg(long, default_value_t = 0.0)]
    pub erase: f64,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Run the command.
pub fn run(a: &AppearanceArgs) -> Result<()> {
    if !(0.0..1.0).contains(&a.holdout) {
        bail!("--holdout {} must be in [0, 1)", a.holdout);
    }
    if !(a.margin > 0.0 && a.margin <= 2.0) {
        bail!("--margin {} must be in (0, 2] (cosine distances lie in [0, 2])", a.margin);
    }
    if !(0.0..=1.0).contains(&a.erase) {
        bail!("--erase {} must be a probability in [0, 1]", a.erase);
    }
    if a.embedding_dim < 1 {
        bail!("--embedding-dim must be at least 1");
    }
    if a.widths.is_empty() || a.widths.len() > 6 || a.widths.iter().any(|&w| w < 1) {
        bail!("--widths {:?}: give 1 to 6 stages (each halves the crop), each at least 1 channel", a.widths);
    }
    let train_sets = a.crops.iter().map(|d| read_dir(d)).collect::<Result<Vec<_>>>()?;
    let eval_sets = a.eval_crops.iter().map(|d| read_dir(d)).collect::<Result<Vec<_>>>()?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let metrics_path = a.out.join("metrics.jsonl");
    let mut metrics =
        std::fs::File::create(&metrics_path).with_context(|| format!("creating {}", metrics_path.display()))?;
    let rule = PairRule { negative_gap: a.negative_gap, co_occurring: !a.gap_only };
    let cfg = TrainConfig {
        steps: a.steps,
        batch: a.batch,
        learning_rate: a.learning_rate,
        margin: a.margin,
        seed: a.seed,
        rule,
        augment: Augment { erase: a.erase, ..Augment::default() },
        log_every: 25,
        net: EmbedConfig { widths: a.widths.clone(), extra_convs: a.extra_convs, embedding_dim: a.embedding_dim },
    };
    let mut families_json = Vec::new();
    let mut report = String::new();
    let mut bands = Vec::new();
    for family in CropFamily::ALL.into_iter().filter(|f| a.family.admits(*f)) {
        let of_family = |sets: &[Vec<FamilyCrops>]| -> Vec<FamilyCrops> {
            sets.iter().flat_map(|s| s.iter().filter(|c| c.family == family).cloned()).collect()
        };
        let train_full = of_family(&train_sets);
        if train_full.is_empty() {
            continue;
        }
        let (train_parts, held_out): (Vec<_>, Vec<_>) = train_full.iter().map(|c| c.split(a.holdout)).unzip();
        let refs: Vec<&FamilyCrops> = train_parts.iter().filter(|c| !c.is_empty()).collect();
        let bar = crate::cli::progress_bar(!a.quiet, a.steps as u64, "steps", family.name());
        let trained = train(&refs, &cfg, |step, line| {
            bar.set_position(step as u64);
            if let Some(l) = line {
                bar.set_message(format!("loss {:.4}", l.loss));
                let mut v = serde_json::to_value(l).unwrap_or_default();
                v["family"] = json!(family.name());
                let _ = writeln!(metrics, "{v}");
            }
        })
        .with_context(|| format!("training the {family} embedder"))?;
        bar.finish_and_clear();
        let mut evaluations = Vec::new();
        for h in held_out.iter().filter(|c| !c.is_empty()) {
            evaluations.push(evaluate(h, "held-out", &trained, rule, a.eval_max_crops, a.seed));
        }
        for e in of_family(&eval_sets) {
            evaluations.push(evaluate(&e, "all", &trained, rule, a.eval_max_crops, a.seed));
        }
        // the threshold shipped with the model: pooled over the held-out parts of its own sequences
        let (mut pos, mut neg) = (Vec::new(), Vec::new());
        for e in evaluations.iter().filter(|e| e.part == "held-out") {
            pos.extend_from_slice(&e.trained_distances.0);
            neg.extend_from_slice(&e.trained_distances.1);
        }
        let pooled = verify(&pos, &neg, TARGET_FMR);
        let file = format!("{}.onnx", family.name());
        let info = ExportInfo {
            family,
            height: train_full[0].height,
            width: train_full[0].width,
            trained_on: a.crops.iter().map(|p| p.display().to_string()).collect(),
            seed: a.seed,
            max_cosine: pooled.map(|v| v.threshold),
        };
        if pooled.is_none() {
            eprintln!("warning: {family}: no held-out pairs (--holdout 0 or too few crops), so the model carries no vibe.max_cosine");
        }
        let model = embedder_onnx(&trained.net, &info)?;
        let path = a.out.join(&file);
        model.write(&path).with_context(|| format!("writing {}", path.display()))?;
        report.push_str(&report_section(family, &trained, &evaluations, pooled.as_ref(), &cfg, &info));
        for (k, e) in evaluations.iter().enumerate() {
            let name = Path::new(&e.source).file_name().map_or(e.source.clone(), |n| n.to_string_lossy().into_owned());
            let tag = format!("{family} {name} {}", e.part);
            bands.push(curve(&format!("{tag}: trained"), &e.trained, k));
            if k == 0 {
                bands.push(curve(&format!("{tag}: untrained"), &e.untrained, 10));
                bands.push(curve(&format!("{tag}: histogram"), &e.histogram, 11));
            }
        }
        families_json.push(json!({
            "family": family.name(),
            "file": file,
            "input": { "height": info.height, "width": info.width, "channels": "BGR", "dtype": "uint8" },
            "embedding_dim": cfg.net.embedding_dim,
            "distance": "cosine, 1 - a.b of unit vectors; accept d <= threshold",
            "max_cosine": pooled.map(|v| v.threshold as f32),
            "threshold_at_1pct_false_matches": pooled.map(|v| v.threshold),
            "true_match_rate_at_threshold": pooled.map(|v| v.tmr),
            "held_out_auc": pooled.map(|v| v.auc),
            "threshold_from": "the trained model on the pooled held-out pairs of its training sequences",
            "trained_on": info.trained_on,
            "steps": cfg.steps,
            "batch": cfg.batch,
            "seed": cfg.seed,
            "margin": cfg.margin,
            "learning_rate": cfg.learning_rate,
            "negative_gap": rule.negative_gap,
            "co_occurring_negatives": rule.co_occurring,
            "holdout": a.holdout,
            "train_seconds": trained.seconds,
            "train_crops": trained.crops,
            "positive_tracklets": trained.positive_tracklets,
            "negative_tracklets": trained.negative_tracklets,
            "architecture": {
                "widths": cfg.net.widths,
                "extra_convs": cfg.net.extra_convs,
                "macs_per_crop": cfg.net.macs(info.height as i64, info.width as i64),
                "parameters": cfg.net.parameters(),
            },
            "evaluations": evaluations,
        }));
    }
    if families_json.is_empty() {
        bail!(
            "no crops of the chosen family in {}",
            a.crops.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
        );
    }
    let doc = json!({ "format": "vibe-appearance", "version": 1, "families": families_json });
    write(&a.out.join("appearance.json"), &serde_json::to_string_pretty(&doc)?)?;
    write(&a.out.join("report.md"), &report)?;
    draw_curves(
        &a.out.join("roc.png"),
        "Appearance verification (ROC)",
        "false-match rate",
        "true-match rate",
        &bands,
    )?;
    vibe_shared::out!("{report}")?;
    Ok(())
}

fn write(path: &Path, text: &str) -> Result<()> {
    Ok(vibe_shared::output::write_atomic(path, text.as_bytes())?)
}

fn curve(label: &str, s: &Scored, colour: usize) -> Band {
    const PALETTE: [RGBColor; 12] = [
        RGBColor(214, 39, 40),
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(23, 190, 207),
        RGBColor(188, 189, 34),
        RGBColor(127, 127, 127),
        RGBColor(110, 110, 110),
        RGBColor(0, 0, 0),
    ];
    Band {
        label: label.to_owned(),
        colour: PALETTE[colour % PALETTE.len()],
        points: s.roc.iter().map(|&(x, y)| (x, y, y, y)).collect(),
    }
}

fn cell(v: &Option<crate::appearance::verification::Verification>) -> String {
    match v {
        Some(v) => format!("{:.3} | {:.3} | {:.3}", v.auc, v.threshold, v.tmr),
        None => "– | – | –".to_owned(),
    }
}

fn report_section(
    family: CropFamily,
    t: &Trained,
    evaluations: &[Evaluation],
    pooled: Option<&crate::appearance::verification::Verification>,
    cfg: &TrainConfig,
    info: &ExportInfo,
) -> String {
    let mut s = format!(
        "## {family} ({}×{}, D = {}, {:.1} MMAC per crop)\n\ntrained on {} crops ({} / {} tracklets give positives / negatives), {} steps × {} pairs, seed {}, {:.1} s\n\n",
        info.height,
        info.width,
        cfg.net.embedding_dim,
        cfg.net.macs(info.height as i64, info.width as i64) as f64 / 1e6,
        t.crops,
        t.positive_tracklets,
        t.negative_tracklets,
        cfg.steps,
        cfg.batch,
        cfg.seed,
        t.seconds
    );
    if let Some(p) = pooled {
        s.push_str(&format!(
            "threshold at 1 % false matches (pooled held-out): **{:.3}** (true-match rate {:.3}, AUC {:.3})\n\n",
            p.threshold, p.tmr, p.auc
        ));
    }
    s.push_str("| set | frames | labels | crops | pos / neg pairs | trained AUC | thr@1% | TMR@1% | untrained AUC | thr | TMR | histogram AUC | thr | TMR |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for e in evaluations {
        s.push_str(&format!(
            "| {} ({}) | {}–{} | {} | {} | {} / {} | {} | {} | {} |\n",
            e.source,
            e.part,
            e.frames.0,
            e.frames.1,
            match e.labels {
                crate::appearance::train::Labels::GtId => "gt_id",
                crate::appearance::train::Labels::Tracklet => "tracklet",
            },
            e.crops,
            e.positives,
            e.negatives,
            cell(&e.trained.verification),
            cell(&e.untrained.verification),
            cell(&e.histogram.verification)
        ));
    }
    s.push('\n');
    s
}
