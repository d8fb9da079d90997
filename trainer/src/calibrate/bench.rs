//! `vibe-train bench calib`: the calibration benchmark as Markdown — PETS09-S2L1 real footage
//! first (the number a user cares about), then the synthetic cameras with known truth.

use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;
use vibe_calib::bench::{
    advisor_result, conditions, markdown, methods, parse_ground_truth, real_footage, run as run_condition,
    subset_result, GroundTruthBox,
};
use vibe_shared::formats::camera::ImageSize;

/// PETS09-S2L1's gt under the shared data folder.
pub const PETS_GT: &str = "data/mot15/train/PETS09-S2L1/gt/gt.txt";

/// Frames whose people give the landmarks (12 spread over the image).
pub const PETS_FRAMES: [u32; 4] = [1, 200, 400, 600];

/// PETS09-S2L1's frame size.
pub const PETS_IMAGE: ImageSize = ImageSize { width: 768, height: 576 };

/// The PETS09-S2L1 table, one row per method.
pub fn pets_table(gt: &Path) -> Result<String> {
    let text = std::fs::read_to_string(gt).with_context(|| format!("reading {}", gt.display()))?;
    let boxes = parse_ground_truth(&text).map_err(|e| anyhow::anyhow!("{}: {e}", gt.display()))?;
    let mut s = String::from(
        "| method | boxes scored | bottom-centre @ 0 m: median m | p95 m | mean m | box centre @ 0.85 m: median m | p95 m | fit RMS px | model |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for m in methods() {
        match real_footage(&boxes, &PETS_FRAMES, PETS_IMAGE, 12, &m.options) {
            Ok(r) => {
                let _ = writeln!(
                    s,
                    "| {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {} |",
                    m.name,
                    r.scored,
                    r.bottom_centre_m.0,
                    r.bottom_centre_m.1,
                    r.bottom_centre_m.2,
                    r.centre_half_height_m.0,
                    r.centre_half_height_m.1,
                    r.calibration.rms_px,
                    r.calibration.model.name()
                );
            }
            Err(e) => {
                let _ = writeln!(s, "| {} | failed: {e} | | | | | | | |", m.name);
            }
        }
    }
    Ok(s)
}

/// Subsets per size in the benchmark's PETS09-S2L1 subsets table.
pub const PETS_SUBSETS: u64 = 10;

/// Landmark counts of the PETS09-S2L1 subsets table (issue 17's targets: 8, 11 and 15).
pub const SUBSET_SIZES: [usize; 5] = [6, 8, 11, 15, 20];

/// Landmarks the advisor check adds.
pub const ADVISED: usize = 3;
/// Subset sizes the advisor check starts from.
pub const ADVISOR_SIZES: [usize; 2] = [6, 8];

/// The advisor check's table ([`vibe_calib::bench::advisor_result`]): median p95 per start size.
pub fn advisor_table(boxes: &[GroundTruthBox], sizes: &[usize], subsets: u64) -> String {
    let mut s = String::from(
        "| landmarks | subsets | median p95: start | + advised | + random | + farthest | advised ≤ random | advised ≤ farthest | predicted RMS before → after | advice to box foot px |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let med = |mut v: Vec<f64>| vibe_calib::synthetic::quantile(&mut v, 0.5);
    for &n in sizes {
        let all: Vec<_> = (1..=subsets).map(|seed| advisor_result(boxes, PETS_IMAGE, n, ADVISED, seed, 1.0)).collect();
        for (seed, r) in (1..=subsets).zip(&all) {
            if let Err(e) = r {
                let _ = writeln!(s, "| {n} + {ADVISED} | subset {seed} failed: {e} | | | | | | | | |");
            }
        }
        let rows: Vec<_> = all.into_iter().filter_map(Result::ok).collect();
        let col = |f: fn(&vibe_calib::bench::AdvisorResult) -> f64| med(rows.iter().map(f).collect());
        let _ = writeln!(
            s,
            "| {n} + {ADVISED} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {} of {} | {} of {} | {:.3} → {:.3} | {:.0} |",
            rows.len(),
            col(|r| r.base),
            col(|r| r.advised),
            col(|r| r.random),
            col(|r| r.farthest),
            rows.iter().filter(|r| r.advised <= r.random).count(),
            rows.len(),
            rows.iter().filter(|r| r.advised <= r.farthest).count(),
            rows.len(),
            col(|r| r.predicted_rms.0),
            col(|r| r.predicted_rms.1),
            col(|r| r.advice_px)
        );
    }
    s
}

/// The PETS09-S2L1 subsets table: for each size, `subsets` seeded subsets with spreads of their
/// own ([`vibe_calib::bench::random_subset`] with `min_window`), every other box scored; per subset the plain
/// homography, the default solve (and the model it chose), the lens model alone and the plane
/// as a camera, and the default's predicted p95; then per size the medians and how often the
/// default's p95 is at or below the homography's.
pub fn pets_subsets_table(boxes: &[GroundTruthBox], sizes: &[usize], subsets: u64, min_window: f64) -> String {
    let mut s = String::from(
        "| landmarks | subset seed | homography median / p95 m | default median / p95 m | chosen model | lens alone p95 m | plane p95 m | default p95 / homography | predicted p95 m |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut summary = String::from(
        "| landmarks | subsets | median p95: homography | default | lens alone | default ≤ homography | default ≤ 1.05 × homography | median predicted / measured p95 |\n|---|---|---|---|---|---|---|---|\n",
    );
    for &n in sizes {
        let mut rows = Vec::new();
        for seed in 1..=subsets {
            match subset_result(boxes, PETS_IMAGE, n, seed, min_window) {
                Ok(r) => {
                    let _ = writeln!(
                        s,
                        "| {n} | {seed} | {:.3} / {:.3} | {:.3} / {:.3} | {} | {:.3} | {:.3} | {:.3} | {:.3} |",
                        r.homography.0,
                        r.homography.1,
                        r.chosen.0,
                        r.chosen.1,
                        r.chosen_model,
                        r.lens.1,
                        r.plane.1,
                        r.chosen.1 / r.homography.1,
                        r.predicted_p95
                    );
                    rows.push(r);
                }
                Err(e) => {
                    let _ = writeln!(s, "| {n} | {seed} | failed: {e} | | | | | | |");
                }
            }
        }
        let med = |mut v: Vec<f64>| vibe_calib::synthetic::quantile(&mut v, 0.5);
        let at_or_below = rows.iter().filter(|r| r.chosen.1 <= r.homography.1).count();
        let within = rows.iter().filter(|r| r.chosen.1 <= 1.05 * r.homography.1).count();
        let _ = writeln!(
            summary,
            "| {n} | {} | {:.3} | {:.3} | {:.3} | {at_or_below} of {} | {within} of {} | {:.2} |",
            rows.len(),
            med(rows.iter().map(|r| r.homography.1).collect()),
            med(rows.iter().map(|r| r.chosen.1).collect()),
            med(rows.iter().map(|r| r.lens.1).collect()),
            rows.len(),
            rows.len(),
            med(rows.iter().map(|r| r.predicted_p95 / r.chosen.1).collect()),
        );
    }
    format!("{summary}\n{s}")
}

/// The whole benchmark: PETS09-S2L1 (when its data is there), then the synthetic table.
pub fn run(scenes: usize, seed: u64, pets_gt: Option<&Path>) -> Result<String> {
    let t0 = Instant::now();
    let mut out = String::new();
    let gt = pets_gt.map(Path::to_path_buf).unwrap_or_else(|| vibe_shared::reference::shared_dir().join(PETS_GT));
    if gt.exists() {
        let _ = writeln!(
            out,
            "PETS09-S2L1: 12 people's feet (frames {PETS_FRAMES:?}) as landmarks, every other box scored\n"
        );
        out.push_str(&pets_table(&gt)?);
        out.push('\n');
        let text = std::fs::read_to_string(&gt).with_context(|| format!("reading {}", gt.display()))?;
        let boxes = parse_ground_truth(&text).map_err(|e| anyhow::anyhow!("{}: {e}", gt.display()))?;
        for (what, min_window) in [("over the whole frame", 1.0), ("in a random window of 45–100 % of each side", 0.45)]
        {
            let _ = writeln!(
                out,
                "PETS09-S2L1, {PETS_SUBSETS} seeded landmark subsets per size drawn {what}, every other box scored\n"
            );
            out.push_str(&pets_subsets_table(&boxes, &SUBSET_SIZES, PETS_SUBSETS, min_window));
            out.push('\n');
        }
        let _ = writeln!(
            out,
            "PETS09-S2L1, the landmark advisor: {PETS_SUBSETS} seeded subsets over the whole frame, then {ADVISED} more landmarks — the boxes nearest the advisor's suggestions, {ADVISED} at random, or {ADVISED} by farthest-point sampling — each solved by default and scored on the same boxes\n"
        );
        out.push_str(&advisor_table(&boxes, &ADVISOR_SIZES, PETS_SUBSETS));
        out.push('\n');
    } else {
        let _ = writeln!(out, "PETS09-S2L1 skipped: {} not found\n", gt.display());
    }
    let mut rows = Vec::new();
    for c in conditions() {
        for m in methods() {
            rows.push(run_condition(&c, &m, scenes, seed));
        }
    }
    let _ = writeln!(out, "Synthetic cameras ({scenes} scenes per condition, seed {seed})\n");
    out.push_str(&markdown(&rows, scenes));
    let _ = writeln!(out, "\ntotal {:.1} s", t0.elapsed().as_secs_f64());
    Ok(out)
}
