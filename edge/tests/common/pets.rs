//! PETS09-S2L1's camera for the tests that work on the ground plane: calibrated from 12
//! ground-truth feet (frames 1, 200, 400, 600, as the calibration benchmark does).
//!
//! Include it with `#[path = "common/pets.rs"] mod pets;` (not through `mod common;`, which
//! also installs the counting allocator).

use std::path::Path;

use vibe_calib::bench::{parse_ground_truth, real_footage};
use vibe_calib::{Camera, SolveOptions};
use vibe_shared::formats::camera::ImageSize;

/// PETS09-S2L1's frame size (vtest.avi's too).
pub const IMAGE: ImageSize = ImageSize { width: 768, height: 576 };

/// Frames the calibration takes its feet from.
pub const CALIBRATION_FRAMES: [u32; 4] = [1, 200, 400, 600];

/// How many ground-truth feet the calibration uses.
pub const CALIBRATION_FEET: usize = 12;

/// The camera calibrated from the ground truth `gt.txt` of the sequence folder `dir`.
pub fn calibrated_camera(dir: &Path) -> Camera {
    let gt_path = dir.join("gt/gt.txt");
    let text = std::fs::read_to_string(&gt_path).unwrap_or_else(|e| panic!("{}: {e}", gt_path.display()));
    let boxes = parse_ground_truth(&text).unwrap_or_else(|e| panic!("{}: {e}", gt_path.display()));
    real_footage(&boxes, &CALIBRATION_FRAMES, IMAGE, CALIBRATION_FEET, &SolveOptions::default())
        .expect("PETS09-S2L1 calibrates from its ground-truth feet")
        .calibration
        .camera
}
