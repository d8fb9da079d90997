//! Tracking with appearance: the embedder reads the video in step with the detections and the
//! ViBe tracker takes the embeddings, in image space and on the ground plane, with a model built
//! by vibe's ONNX writer to the appearance contract.

#[path = "common/pets.rs"]
mod pets;

use std::path::Path;

use vibe_edge::appearance::{test_model, Embedder, VideoEmbeddings};
use vibe_edge::source::VideoSource;
use vibe_edge::track::run::{
    camera_ground, detections_by_frame, track_detections, track_detections_with_features, RunOptions,
};
use vibe_edge::track::{ImageSpace, ViBeConfig};
use vibe_shared::formats::crops::CropFamily;
use vibe_shared::formats::mot::{read_mot, MotKind};
use vibe_shared::testdata::require;
use vibe_shared::Detection;

const DIM: usize = 8;

fn model(dir: &Path) -> std::path::PathBuf {
    let weights: Vec<f32> = (0..3 * DIM).map(|i| ((i as f32 + 1.0) * 0.9).sin()).collect();
    let path = dir.join("person.onnx");
    std::fs::write(&path, test_model(CropFamily::Person, DIM, &weights).unwrap()).unwrap();
    path
}

fn features(video: &Path, model: &Path) -> VideoEmbeddings<VideoSource> {
    let embedder = Embedder::load(model, 1, 64).unwrap();
    VideoEmbeddings::new(VideoSource::open(video).unwrap(), video.display().to_string(), embedder)
}

/// TUD-Campus's video and detection file (or a printed skip naming `test`).
fn tud_campus(test: &str) -> Option<(std::path::PathBuf, std::path::PathBuf)> {
    let seq = "data/mot15/train/TUD-Campus";
    Some((require(&format!("{seq}/TUD-Campus.mp4"), test)?, require(&format!("{seq}/det/det.txt"), test)?))
}

fn detections(det: &Path, last_frame: u32) -> Vec<Detection> {
    let mut d = detections_by_frame(&read_mot(det, MotKind::Detections).unwrap());
    d.retain(|d| d.frame <= last_frame);
    d
}

/// With stage 1 gated shut (a negative radius) and a cosine gate that admits every pair of unit
/// vectors (distance ≤ 2), features change nothing: the run equals the run without them. With
/// the default gates the appearance stage makes matches.
#[test]
fn tud_campus_in_image_space() {
    let name = "tud_campus_in_image_space";
    let Some((video, det)) = tud_campus(name) else { return };
    let dir = tempfile::tempdir().unwrap();
    let model = model(dir.path());
    let dets = detections(&det, u32::MAX);
    let neutral = RunOptions {
        vibe: ViBeConfig { appearance_radius: -1.0, max_cosine: 2.5, feature_dim: DIM, ..ViBeConfig::default() },
        ..RunOptions::default()
    };
    let without = track_detections(&dets, &neutral, ImageSpace, |_, _| {});
    let mut f = features(&video, &model);
    let with = track_detections_with_features(&dets, &neutral, ImageSpace, &mut f, |_, _| {}).unwrap();
    assert!(!without.is_empty());
    assert_eq!(with.tracks, without);
    assert_eq!(with.stage_counts[0], 0);
    assert_eq!(f.frames_embedded(), 71);

    let options =
        RunOptions { vibe: ViBeConfig { feature_dim: DIM, ..ViBeConfig::default() }, ..RunOptions::default() };
    let mut f = features(&video, &model);
    let run = track_detections_with_features(&dets, &options, ImageSpace, &mut f, |_, _| {}).unwrap();
    assert!(run.stage_counts[0] > 0, "{:?}", run.stage_counts);
    assert!(!run.tracks.is_empty());
    eprintln!("TUD-Campus with the test embedder: matches by stage {:?}", run.stage_counts);

    // a video shorter than the detections is an error naming it
    let mut late = dets.clone();
    late.push(Detection { frame: 500, ..dets[0] });
    let mut f = features(&video, &model);
    let e = track_detections_with_features(&late, &options, ImageSpace, &mut f, |_, _| {}).unwrap_err();
    assert!(e.to_string().contains("TUD-Campus.mp4") && e.to_string().contains("frame 500"), "{e}");
}

/// The same on the ground plane of PETS09-S2L1 (vtest.avi, its first 150 frames).
#[test]
fn pets_on_the_ground_plane() {
    let name = "pets_on_the_ground_plane";
    let (Some(seq), Some(video)) =
        (require("data/mot15/train/PETS09-S2L1", name), require("data/video/vtest.avi", name))
    else {
        return;
    };
    let camera = pets::calibrated_camera(&seq);
    let dir = tempfile::tempdir().unwrap();
    let model = model(dir.path());
    let dets = detections(&seq.join("det/det.txt"), 150);
    let neutral = RunOptions {
        vibe: ViBeConfig { appearance_radius: -1.0, max_cosine: 2.5, feature_dim: DIM, ..ViBeConfig::default() },
        ..RunOptions::default()
    };
    let without = track_detections(&dets, &neutral, camera_ground(&camera), |_, _| {});
    let mut f = features(&video, &model);
    let with = track_detections_with_features(&dets, &neutral, camera_ground(&camera), &mut f, |_, _| {}).unwrap();
    assert!(!without.is_empty() && without.iter().all(|t| t.ground.is_some()));
    assert_eq!(with.tracks, without);

    let options =
        RunOptions { vibe: ViBeConfig { feature_dim: DIM, ..ViBeConfig::default() }, ..RunOptions::default() };
    let mut f = features(&video, &model);
    let run = track_detections_with_features(&dets, &options, camera_ground(&camera), &mut f, |_, _| {}).unwrap();
    assert!(run.stage_counts[0] > 0, "{:?}", run.stage_counts);
    eprintln!("PETS09-S2L1 (150 frames, ground plane) with the test embedder: matches by stage {:?}", run.stage_counts);
}

/// The same runner drives Deep SORT (through the `FeatureTracker` trait): its appearance cascade
/// makes matches with the embeddings.
#[test]
fn deep_sort_runs_on_the_same_features() {
    use vibe_edge::track::deepsort::{DeepSortConfig, DeepSortTracker};
    use vibe_edge::track::run::run_sequence_with_features;
    let name = "deep_sort_runs_on_the_same_features";
    let Some((video, det)) = tud_campus(name) else { return };
    let dir = tempfile::tempdir().unwrap();
    let model = model(dir.path());
    let dets = detections(&det, u32::MAX);
    let mut tracker = DeepSortTracker::new(DeepSortConfig { feature_dim: DIM, ..DeepSortConfig::default() });
    let mut f = features(&video, &model);
    let tracks = run_sequence_with_features(&mut tracker, &dets, &mut f, |_, _| {}).unwrap();
    assert!(!tracks.is_empty());
    assert!(tracker.match_counts()[0] > 0, "{:?}", tracker.match_counts());
}

/// `vibe-edge track --appearance M --video V`: the run reports its appearance matches and which
/// threshold it used.
#[test]
fn the_track_command_takes_an_appearance_model() {
    let name = "the_track_command_takes_an_appearance_model";
    let Some((video, det)) = tud_campus(name) else { return };
    let dir = tempfile::tempdir().unwrap();
    model(dir.path());
    let out = dir.path().join("tracks.txt");
    let run = |extra: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_vibe-edge"))
            .arg("track")
            .arg("--detections")
            .arg(&det)
            .arg("--out")
            .arg(&out)
            .arg("--appearance")
            .arg(dir.path())
            .arg("--video")
            .arg(&video)
            .args(extra)
            .output()
            .unwrap();
        (o.status.success(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let (ok, stderr) = run(&[]);
    assert!(ok, "{stderr}");
    assert!(stderr.contains("max cosine distance 0.2 (default"), "{stderr}");
    assert!(stderr.contains("appearance: 71 frames embedded"), "{stderr}");
    assert!(read_mot(&out, MotKind::Tracks).is_ok());
    let (ok, stderr) = run(&["--max-cosine", "0.5"]);
    assert!(ok && stderr.contains("max cosine distance 0.5 (--max-cosine)"), "{stderr}");
    // --appearance without --video is refused by the argument parser
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_vibe-edge"))
        .arg("track")
        .arg("--detections")
        .arg(&det)
        .arg("--out")
        .arg(&out)
        .arg("--appearance")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--video"));
}
