//! Detector accuracy on real ground truth: person recall and precision at IoU 0.5 on
//! PETS09-S2L1 (vtest.avi against MOT15's gt, conf ≥ 1; video frame n = MOT frame n + 1), on
//! every 10th frame at score ≥ 0.3 — the setting of the Python reference in
//! ../shared/models/README.md (YOLOX-nano fp32: recall 0.90, precision 0.78).
//!
//! Two protocols, both reported: *strict* drops the conf-0 ground-truth rows and counts every
//! detection; *ignore* (MOTChallenge's distractor handling) also drops the detections that match
//! a conf-0 row. On this sequence 16 YOLOX boxes lie on conf-0 people, which is the whole gap
//! between the two precisions; the Python reference's 0.90 / 0.78 is the *ignore* protocol's.

use std::collections::BTreeMap;

use vibe_edge::detect::eval::{MatchCounts, MATCH_IOU};
use vibe_edge::detect::{run, Detector, DetectorConfig, ModelKind, NmsMode, Resample, ScoreThresholds};
use vibe_edge::source::VideoSource;
use vibe_shared::formats::mot::{read_mot, MotKind};
use vibe_shared::{BBox, RoadUserClass};

/// Frames between detected frames (as in the reference).
const EVERY: u64 = 10;

/// PETS counts under the strict and the ignore protocol.
struct PetsCounts {
    strict: MatchCounts,
    ignore: MatchCounts,
}

fn pets_counts(
    kind: ModelKind,
    score: f32,
    nms_mode: NmsMode,
    resample: Option<Resample>,
    test: &str,
) -> Option<PetsCounts> {
    let video = vibe_shared::testdata::require("data/video/vtest.avi", test)?;
    let gt_path = vibe_shared::testdata::require("data/mot15/train/PETS09-S2L1/gt/gt.txt", test)?;
    // `VIBE_PETS_YOLOX_MODEL` scores another YOLOX file (an int8 quantisation) in the YOLOX test.
    let other = std::env::var_os("VIBE_PETS_YOLOX_MODEL").filter(|_| kind == ModelKind::Yolox);
    let model = match other {
        Some(p) => std::path::PathBuf::from(p),
        None => vibe_shared::testdata::require(&format!("models/{}", kind.default_file()), test)?,
    };
    // (scored boxes, conf-0 boxes) per MOT frame.
    let mut gt: BTreeMap<u32, (Vec<BBox>, Vec<BBox>)> = BTreeMap::new();
    for row in read_mot(&gt_path, MotKind::Tracks).unwrap() {
        let entry = gt.entry(row.frame).or_default();
        if row.score >= 1.0 {
            entry.0.push(row.bbox)
        } else {
            entry.1.push(row.bbox)
        }
    }
    let config = DetectorConfig {
        kind,
        model: Some(model),
        thresholds: ScoreThresholds::uniform(score),
        nms_mode,
        resample,
        ..DetectorConfig::default()
    };
    let mut detector = Detector::new(&config).unwrap();
    let mut source = VideoSource::open(&video).unwrap();
    let options = run::VideoOptions { every: EVERY, ..run::VideoOptions::default() };
    let report = run::detect_video(&mut source, &mut detector, &options, |_, _| {}).unwrap();
    assert!(report.stopped.is_none(), "{:?}", report.stopped);
    assert_eq!(report.frames_read, 795);
    assert_eq!(report.frames_detected, 80);
    let (mut strict, mut ignore) = (MatchCounts::default(), MatchCounts::default());
    let none = (Vec::new(), Vec::new());
    for frame in (0..report.frames_read).step_by(EVERY as usize).map(|i| i as u32 + 1) {
        let dets: Vec<BBox> = report
            .rows
            .iter()
            .filter(|r| r.frame == frame && r.class() == Some(RoadUserClass::Pedestrian))
            .map(|r| r.bbox)
            .collect();
        let (scored, conf0) = gt.get(&frame).unwrap_or(&none);
        strict.add_frame(&dets, scored, MATCH_IOU);
        ignore.add_frame_with_ignored(&dets, scored, conf0, MATCH_IOU);
    }
    for (name, c) in [("strict", strict), ("ignore", ignore)] {
        eprintln!(
            "PETS09-S2L1 {} ({}) score ≥ {score}, NMS {nms_mode:?}, resample {resample:?}, {name}: recall {:.3}, precision {:.3}, F1 {:.3} ({} matched, {} detected, {} gt)",
            kind.name(),
            detector.model_path().display(),
            c.recall(),
            c.precision(),
            c.f1(),
            c.matched,
            c.detected,
            c.reference
        );
    }
    Some(PetsCounts { strict, ignore })
}

#[test]
fn yolox_nano_matches_the_python_reference_on_pets() {
    if std::env::var_os("VIBE_PETS_YOLOX_MODEL").is_some() {
        // Another model: print its numbers only (the assertions are the fp32 model's).
        pets_counts(
            ModelKind::Yolox,
            0.3,
            NmsMode::ClassAware,
            None,
            "yolox_nano_matches_the_python_reference_on_pets",
        );
        return;
    }
    let Some(PetsCounts { strict, ignore }) = pets_counts(
        ModelKind::Yolox,
        0.3,
        NmsMode::ClassAware,
        None,
        "yolox_nano_matches_the_python_reference_on_pets",
    ) else {
        return;
    };
    assert!((ignore.recall() - 0.90).abs() <= 0.01, "recall {:.3}, reference 0.90", ignore.recall());
    assert!((ignore.precision() - 0.78).abs() <= 0.01, "precision {:.3}, reference 0.78", ignore.precision());
    // Measured 0.904 / 0.758 (BENCHMARKS.md): the strict protocol only costs precision.
    assert!((strict.recall() - 0.904).abs() <= 0.01, "strict recall {:.3}", strict.recall());
    assert!((strict.precision() - 0.758).abs() <= 0.01, "strict precision {:.3}", strict.precision());
}

#[test]
fn fastestdet_is_near_its_reference_on_pets() {
    // Reference (README): recall 0.79 / precision 0.50 at score 0.5, matching protocol not stated.
    // Measured (BENCHMARKS.md): bilinear resize 0.824 / 0.456; pixel-area resize (FastestDet's own
    // demo) 0.820 / 0.479. Class-agnostic NMS (also the demo's) changes no count by more than 2,
    // so it does not explain the gap.
    let test = "fastestdet_is_near_its_reference_on_pets";
    let fd = ModelKind::FastestDet;
    let Some(PetsCounts { ignore: c, .. }) = pets_counts(fd, 0.5, NmsMode::ClassAware, None, test) else {
        return;
    };
    let Some(PetsCounts { ignore: a, .. }) = pets_counts(fd, 0.5, NmsMode::Agnostic, None, test) else {
        return;
    };
    let Some(PetsCounts { ignore: area, .. }) = pets_counts(fd, 0.5, NmsMode::ClassAware, Some(Resample::Area), test)
    else {
        return;
    };
    pets_counts(fd, 0.3, NmsMode::ClassAware, None, test);
    assert!((c.recall() - 0.824).abs() <= 0.01, "recall {:.3}, measured 0.824", c.recall());
    assert!((c.precision() - 0.456).abs() <= 0.01, "precision {:.3}, measured 0.456", c.precision());
    assert!(
        a.matched.abs_diff(c.matched) <= 2 && a.detected.abs_diff(c.detected) <= 2,
        "agnostic {a:?} vs aware {c:?}"
    );
    assert!((area.recall() - 0.820).abs() <= 0.01, "area recall {:.3}, measured 0.820", area.recall());
    assert!((area.precision() - 0.479).abs() <= 0.01, "area precision {:.3}, measured 0.479", area.precision());
}
