//! The model choice on real footage nobody here calibrated: PETS09-S2L1's ground truth (people's
//! feet in the image and on the ground, ../shared/data), landmark subsets of 6 to 20 people drawn
//! with seeded random spreads, every other box scored. The solve must never end more than 5 %
//! above the plain image → ground homography from the same landmarks (the model a user fits in
//! three lines), and must be below it over the subsets (the median subset's p95).

use vibe_calib::bench::{parse_ground_truth, subset_result};
use vibe_shared::formats::camera::ImageSize;

const GT: &str = "data/mot15/train/PETS09-S2L1/gt/gt.txt";
const IMAGE: ImageSize = ImageSize { width: 768, height: 576 };

#[test]
fn the_chosen_model_is_never_worse_than_the_homography_on_pets_subsets() {
    let Some(gt) =
        vibe_shared::testdata::require(GT, "the_chosen_model_is_never_worse_than_the_homography_on_pets_subsets")
    else {
        return;
    };
    let boxes = parse_ground_truth(&std::fs::read_to_string(gt).unwrap()).unwrap();
    let mut ratios = Vec::new();
    let mut lines = Vec::new();
    let (mut chosen, mut homography) = (Vec::new(), Vec::new());
    // landmarks over the whole frame, and in a random window of the frame (the rest left to
    // extrapolation); seeds other than the benchmark table's 1..=10, on which the rule was set
    for (min_window, seeds) in [(1.0, 101..=103), (0.45, 104..=106)] {
        for n in [6, 8, 11, 15, 20] {
            for seed in seeds.clone() {
                let r = subset_result(&boxes, IMAGE, n, seed, min_window).unwrap();
                let ratio = r.chosen.1 / r.homography.1;
                lines.push(format!(
                "{n} landmarks, window ≥ {min_window}, subset {seed}: p95 {:.3} m ({}) vs homography {:.3} m, ratio {ratio:.3}",
                r.chosen.1, r.chosen_model, r.homography.1
            ));
                ratios.push(ratio);
                chosen.push(r.chosen.1);
                homography.push(r.homography.1);
            }
        }
    }
    let text = lines.join("\n");
    println!("{text}");
    for (l, r) in lines.iter().zip(&ratios) {
        assert!(*r <= 1.05, "more than 5 % above the homography: {l}\n{text}");
    }
    // below it over the subsets: the median subset's p95 under the chosen models is below the
    // median subset's under the homography
    let med = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
    };
    let (chosen, homography) = (med(chosen), med(homography));
    assert!(chosen < homography, "median p95 {chosen:.4} m is not below the homography's {homography:.4} m\n{text}");
}
