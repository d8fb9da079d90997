//! `vibe-edge run` scored on real footage with ground truth: vtest.avi (PETS09-S2L1; video frame
//! n = MOT frame n + 1) through the whole pipeline (threads, batch mode, YOLOX-nano on people,
//! the ViBe tracker on the ground plane through a camera calibrated from 12 ground-truth feet),
//! its MOTChallenge tracks scored against MOT15's gt (MOTChallenge conventions: gt rows with
//! conf < 1 dropped, a match needs IoU ≥ 0.5), beside SORT run on the very detections the
//! pipeline exported; and the same run paced to half the frame rate (`source.rate_hz`), scored
//! on the frames it saw beside the full run on the same frames. `-- --nocapture` prints the
//! tables of BENCHMARKS.md.

#[path = "common/pets.rs"]
mod pets;

use std::path::{Path, PathBuf};
use std::process::Command;

use vibe_edge::track::run::{detections_by_frame, track_detections, track_image_space, RunOptions, TrackerKind};
use vibe_edge::track::ViBeConfig;
use vibe_shared::formats::camera::format_camera;
use vibe_shared::formats::mot::{read_mot, MotKind, MotRow};
use vibe_shared::mot_metrics::{boxes, evaluate, IouMatcher, Metrics};
use vibe_shared::testdata::require;
use vibe_shared::RoadUserClass;

const BIN: &str = env!("CARGO_BIN_EXE_vibe-edge");

/// Frames of vtest.avi (= PETS09-S2L1's 795).
const FRAMES: usize = 795;

/// Lower bounds (%), a few points under what was measured (2026-12-12, YOLOX-nano fp32 at
/// score ≥ 0.3: `run` IDF1 54.6, MOTA 60.7, 47 ID switches; SORT on the same detections 43.3,
/// 57.9, 64): a regression anywhere in detector → tracker → exporter fails them. A batch run is
/// lossless and deterministic (thread timing does not change what the tracker sees), so the
/// margin is for other ONNX Runtime builds and CPUs, not for run-to-run noise.
const MIN_RUN_IDF1: f64 = 51.0;
const MIN_RUN_MOTA: f64 = 57.0;

fn the_one(dir: &Path, prefix: &str) -> PathBuf {
    let found: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            name.starts_with(prefix) && name.ends_with(".txt")
        })
        .collect();
    assert_eq!(found.len(), 1, "one completed {prefix} file in {}: {found:?}", dir.display());
    found.into_iter().next().unwrap()
}

fn score(gt: &[MotRow], hyp: &[MotRow]) -> Metrics {
    Metrics::from_counts(&evaluate(&IouMatcher::MOTCHALLENGE, &boxes(gt, Some(1.0)), &boxes(hyp, None)).unwrap())
}

/// `vibe-edge run` (threads, batch) over vtest.avi with `source` lines added to `[source]`:
/// the exported MOTChallenge tracks and detections.
fn run_pipeline(
    video: &Path,
    model: &Path,
    camera: &vibe_calib::Camera,
    tag: &str,
    source: &str,
) -> (Vec<MotRow>, Vec<MotRow>, String) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("pets.toml"), format_camera(&camera.to_file()).unwrap()).unwrap();
    // people only: the other classes' thresholds above any score
    let config = format!(
        "[source]\nvideo = {:?}\n{source}\n[detector]\nmodel = {:?}\nscore = 0.3\n\
         class_score = {{ car = 1.0, bus = 1.0, truck = 1.0, bicycle = 1.0 }}\n\
         [tracker]\ncamera = \"pets.toml\"\n\
         [export]\ndir = \"out\"\ntrajectories = true\nmot = true\nmot_detections = true\n\
         [metrics]\nport = 0\n[pipeline]\nmode = \"threads\"\nservice_prefix = \"vibe/test/pets-{tag}-{}\"\n",
        video.display().to_string(),
        model.display().to_string(),
        std::process::id()
    );
    let config_path = dir.path().join("edge.toml");
    std::fs::write(&config_path, config).unwrap();
    let started = std::time::Instant::now();
    let out = Command::new(BIN).arg("run").arg("--config").arg(&config_path).output().expect("run vibe-edge");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{stderr}");
    eprintln!("vibe-edge run ({tag}): {:.1} s", started.elapsed().as_secs_f64());
    let out_dir = dir.path().join("out");
    let tracks = read_mot(&the_one(&out_dir, "tracks-"), MotKind::Tracks).unwrap();
    let dets = read_mot(&the_one(&out_dir, "detections-"), MotKind::Detections).unwrap();
    (tracks, dets, stderr)
}

/// The rows of odd MOT frames (the even 0-based source frames a 10 fps → 5 Hz pacing keeps).
fn odd_frames(rows: &[MotRow]) -> Vec<MotRow> {
    rows.iter().filter(|r| r.frame % 2 == 1).cloned().collect()
}

#[test]
fn run_on_pets_scores_beside_sort_on_the_same_detections() {
    let test = "run_on_pets_scores_beside_sort_on_the_same_detections";
    let Some(video) = require("data/video/vtest.avi", test) else { return };
    let Some(model) = require("models/yolox_nano.onnx", test) else { return };
    let Some(seq) = require("data/mot15/train/PETS09-S2L1", test) else { return };
    let camera = pets::calibrated_camera(&seq);

    let (tracks, det_rows, stderr) = run_pipeline(&video, &model, &camera, "full", "");
    assert!(stderr.contains(&format!("processed {FRAMES} frames")), "{stderr}");
    assert!(stderr.contains("dropped 0;"), "batch mode is lossless: {stderr}");
    assert!(det_rows.iter().all(|r| r.class() == Some(RoadUserClass::Pedestrian)), "people only");
    let frames_with_dets = det_rows.iter().map(|r| r.frame).collect::<std::collections::BTreeSet<_>>();
    assert!(frames_with_dets.len() > FRAMES * 9 / 10, "{} of {FRAMES} frames have detections", frames_with_dets.len());
    assert!(det_rows.iter().all(|r| (1..=FRAMES as u32).contains(&r.frame)));
    assert!(tracks.iter().all(|r| (1..=FRAMES as u32).contains(&r.frame)));

    let gt = read_mot(&seq.join("gt/gt.txt"), MotKind::Tracks).unwrap();
    let run = score(&gt, &tracks);
    let dets = detections_by_frame(&det_rows);
    let sort_rows =
        track_image_space(&dets, &RunOptions { kind: TrackerKind::Sort, ..RunOptions::default() }, |_, _| {});
    let sort = score(&gt, &sort_rows.iter().map(MotRow::from_track).collect::<Vec<_>>());
    // the pipeline's tracker, offline on the exported detections (rounded to 0.01 px): how much
    // of `run`'s number is the tracker and how much the runtime around it
    // (the runtime's tracker runs at the file's frame rate; its other settings are the defaults)
    let fps = vibe_edge::source::VideoSource::open(&video).unwrap().fps();
    let vibe = RunOptions { vibe: ViBeConfig { frame_rate: fps, ..ViBeConfig::default() }, ..RunOptions::default() };
    let offline_rows = track_detections(&dets, &vibe, vibe_edge::track::run::camera_ground(&camera), |_, _| {});
    let offline = score(&gt, &offline_rows.iter().map(MotRow::from_track).collect::<Vec<_>>());

    print_table(
        "PETS09-S2L1 (vtest.avi, YOLOX-nano)",
        &[
            ("`vibe-edge run` (ViBe, ground plane)", &run),
            ("ViBe offline on the exported detections", &offline),
            ("SORT on the exported detections", &sort),
        ],
    );
    println!("({} detections, {} track rows)", det_rows.len(), tracks.len());

    // Paced to half the rate (source.rate_hz = 5 of 10 fps): every other frame skipped on
    // purpose. The frame numbers show the gap (only odd MOT frames), the tracker runs at the
    // paced rate, and it keeps its identities: scored on the frames it saw, against the full
    // run scored on the same frames.
    let (paced_tracks, paced_dets, paced_err) = run_pipeline(&video, &model, &camera, "paced", "rate_hz = 5.0");
    assert!(paced_err.contains("processed"), "{paced_err}");
    assert!(paced_dets.iter().chain(&paced_tracks).all(|r| r.frame % 2 == 1), "pacing keeps the even source frames");
    assert!(paced_dets.len() * 2 > det_rows.len() * 9 / 10, "{} of {} detections", paced_dets.len(), det_rows.len());
    let gt_seen = odd_frames(&gt);
    let full_seen = score(&gt_seen, &odd_frames(&tracks));
    let paced = score(&gt_seen, &paced_tracks);
    print_table(
        "paced to 5 Hz, on the frames it saw",
        &[("`vibe-edge run`, every frame", &full_seen), ("`vibe-edge run`, `rate_hz = 5`", &paced)],
    );
    assert!(100.0 * run.idf1 > MIN_RUN_IDF1, "run IDF1 {:.2} ≤ {MIN_RUN_IDF1}", 100.0 * run.idf1);
    assert!(100.0 * run.mota > MIN_RUN_MOTA, "run MOTA {:.2} ≤ {MIN_RUN_MOTA}", 100.0 * run.mota);
    assert!(
        run.idf1 > sort.idf1,
        "run IDF1 {:.2} not above SORT's {:.2} on the same detections",
        100.0 * run.idf1,
        100.0 * sort.idf1
    );
    // measured: paced IDF1 56.9 / MOTA 59.0 against 54.8 / 60.1 for every frame on the same
    // frames (stepping the tracker once per skipped frame instead would delete every tentative
    // track on the empty frame and confirm none)
    assert!(
        paced.idf1 > full_seen.idf1 - 0.03,
        "paced IDF1 {:.2} more than 3 points under every frame's {:.2}",
        100.0 * paced.idf1,
        100.0 * full_seen.idf1
    );
    assert!(
        paced.mota > full_seen.mota - 0.04,
        "paced MOTA {:.2} vs {:.2}",
        100.0 * paced.mota,
        100.0 * full_seen.mota
    );
    // the runtime feeds its tracker exactly what it exported (measured: identical numbers; the
    // point allows for the 0.01 px rounding of the exported boxes flipping one association)
    assert!(
        (run.idf1 - offline.idf1).abs() <= 0.01,
        "run IDF1 {:.2} vs the same tracker offline {:.2}: the runtime lost or changed input",
        100.0 * run.idf1,
        100.0 * offline.idf1
    );
}

/// One Markdown table of IDF1, MOTA, ID switches and track count, a row per run.
fn print_table(title: &str, rows: &[(&str, &Metrics)]) {
    println!("| {title} | IDF1 | MOTA | ID sw. | NT |");
    println!("|---|---:|---:|---:|---:|");
    for (name, m) in rows {
        println!(
            "| {name} | {:.1} | {:.1} | {} | {} |",
            100.0 * m.idf1,
            100.0 * m.mota,
            m.num_switches,
            m.num_unique_tracks
        );
    }
}
