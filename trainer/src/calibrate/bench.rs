//! `vibe-train bench calib`: the calibration benchmark as Markdown — PETS09-S2L1 real footage
//! first (the number a user cares about), then the synthetic cameras with known truth.

use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;
use vibe_calib::bench::{conditions, markdown, methods, parse_ground_truth, real_footage, run as run_condition};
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
        "| method | boxes scored | bottom-centre @ 0 m: median m | p95 m | mean m | box centre @ 0.85 m: median m | p95 m | fit RMS px | refinement used |\n|---|---|---|---|---|---|---|---|---|\n",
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
                    r.calibration.refined_with.map_or("-".into(), |w| format!("{w:?}"))
                );
            }
            Err(e) => {
                let _ = writeln!(s, "| {} | failed: {e} | | | | | | | |", m.name);
            }
        }
    }
    Ok(s)
}

/// The whole benchmark: PETS09-S2L1 (when its data is there), then the synthetic table.
pub fn run(scenes: usize, seed: u64, pets_gt: Option<&Path>) -> Result<String> {
    let t0 = Instant::now();
    let mut out = String::new();
    let gt = pets_gt.map(Path::to_path_buf).unwrap_or_else(|| vibe_shared::testdata::shared_dir().join(PETS_GT));
    if gt.exists() {
        let _ = writeln!(
            out,
            "PETS09-S2L1: 12 people's feet (frames {PETS_FRAMES:?}) as landmarks, every other box scored\n"
        );
        out.push_str(&pets_table(&gt)?);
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
