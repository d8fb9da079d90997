//! `vibe-edge run` with the appearance embedder (`[appearance]`, issue 10) on real footage
//! (../shared/data/video/vtest.avi): the detector stage embeds each frame's detections into the
//! detection batch, the tracker stage feeds them to the ViBe tracker's appearance stage — in
//! threads and in process mode — and a bad model is one line naming the configuration key before
//! any stage starts. Each test uses its own iceoryx2 service prefix (with the pid).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use vibe_edge::appearance::test_model;
use vibe_shared::formats::crops::CropFamily;
use vibe_shared::formats::trajectory::read_trajectories;

#[path = "common/run.rs"]
mod run_common;
use run_common::{run_with, video, write_config, BIN};

/// Embedding length of the test model.
const DIM: usize = 32;

/// A person model of `dim` floats (fixed weights: the mean colour of a crop, mixed) in `dir`.
fn person_model(dir: &Path, dim: usize) -> PathBuf {
    let weights: Vec<f32> = (0..3 * dim).map(|i| ((i as f32 + 1.0) * 0.9).sin()).collect();
    let path = dir.join(format!("person-{dim}.onnx"));
    std::fs::write(&path, test_model(CropFamily::Person, dim, &weights).unwrap()).unwrap();
    path
}

fn run(config: &Path, args: &[&str]) -> Output {
    // the stage processes' summaries are `info` logs
    run_with(config, args, &[("RUST_LOG", "vibe_edge=info")])
}

/// The tracker's appearance (stage 1) matches the run's summary reports.
fn appearance_matches(stderr: &str) -> Option<u64> {
    let key = "tracker matches by stage: appearance ";
    let at = stderr.find(key)? + key.len();
    stderr[at..].split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
}

/// The CSV rows of one run's output folder.
fn rows(dir: &Path) -> usize {
    let out = dir.join("out");
    let csv: Vec<PathBuf> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "csv"))
        .collect();
    assert_eq!(csv.len(), 1, "one hour: {csv:?}");
    read_trajectories(&csv[0]).expect("the CSV reads back").rows.len()
}

fn appearance(model: &Path) -> String {
    format!("[appearance]\nmodel = {:?}\n", model.display().to_string())
}

#[test]
fn threads_run_feeds_embeddings_to_the_tracker() {
    let Some(video) = video() else { return };
    let dir = tempfile::tempdir().unwrap();
    let model = person_model(dir.path(), DIM);
    let with = dir.path().join("with");
    std::fs::create_dir(&with).unwrap();
    let config = write_config(&with, "app-threads", &video, 60, &appearance(&model));
    let out = run(&config, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("processed 60 frames") && stderr.contains("dropped 0;"), "{stderr}");
    assert!(stderr.contains("embedder (in the detector's time): 60 frames"), "every frame embedded: {stderr}");
    assert!(stderr.contains("tracker uses appearance"), "the tracker logs its setting: {stderr}");
    let stage1 = appearance_matches(&stderr).expect("the summary counts the tracker's matches");
    assert!(stage1 > 0, "the tracker matched nothing by appearance: {stderr}");
    let with_rows = rows(&with);
    assert!(with_rows > 100, "{with_rows} rows");

    // the same run without [appearance]: no embedder, no appearance match, tracks all the same
    let without = dir.path().join("without");
    std::fs::create_dir(&without).unwrap();
    let config = write_config(&without, "app-none", &video, 60, "");
    let out = run(&config, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(!stderr.contains("embedder (in"), "{stderr}");
    assert_eq!(appearance_matches(&stderr), Some(0), "{stderr}");
    let without_rows = rows(&without);
    assert!(without_rows > 100, "{without_rows} rows");
}

#[test]
fn process_mode_passes_embeddings_between_processes() {
    let Some(video) = video() else { return };
    let dir = tempfile::tempdir().unwrap();
    let model = person_model(dir.path(), DIM);
    let config = write_config(dir.path(), "app-procs", &video, 40, &appearance(&model));
    let out = run(&config, &["--processes"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // the tracker process logs its summary at the end: stage 1 matched on embeddings that came
    // from the detector process through shared memory
    let stage1 = appearance_matches(&stderr).expect("the tracker process's summary");
    assert!(stage1 > 0, "{stderr}");
    assert!(stderr.contains("embedder (in the detector's time): 40 frames"), "{stderr}");
    assert!(rows(dir.path()) > 50);
}

/// `vibe-edge run` fails at once with one line that names `needles`.
fn fails_naming(config: &Path, needles: &[&str]) {
    let out = Command::new(BIN).arg("run").arg("--config").arg(config).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    for n in needles {
        assert!(err.contains(n), "{n:?} missing from: {err}");
    }
}

#[test]
fn bad_appearance_models_are_one_line_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    // no video needed: the checks come first (a missing video would be named otherwise)
    let video = dir.path().join("v.avi");
    std::fs::write(&video, b"not a video").unwrap();
    let missing = write_config(dir.path(), "app-bad", &video, 10, "[appearance]\nmodel = \"nope.onnx\"\n");
    fails_naming(&missing, &["edge.toml", "appearance.model", "nope.onnx"]);
    // the model checks run after the detector's model is found
    let Some(detector) = vibe_shared::testdata::require("models/yolox_nano.onnx", "bad_appearance_models") else {
        return;
    };
    // longer embeddings than a detection batch carries
    let long = person_model(dir.path(), vibe_edge::wire::MAX_EMBEDDING_DIM + 1);
    let config = write_config(dir.path(), "app-bad", &video, 10, &appearance(&long));
    fails_naming(&config, &["edge.toml", "appearance.model", "129-float", "MAX_EMBEDDING_DIM"]);
    // a file that is not an appearance model (the detector's): its metadata is named
    let config = write_config(dir.path(), "app-bad", &video, 10, &appearance(&detector));
    fails_naming(&config, &["edge.toml:18: field `appearance.model`", "metadata"]);
}

#[test]
fn config_check_reports_where_the_threshold_comes_from() {
    let dir = tempfile::tempdir().unwrap();
    let model = person_model(dir.path(), DIM);
    let video = dir.path().join("v.avi");
    std::fs::write(&video, b"").unwrap(); // `config --check` wants the video file to exist
    let check = |extra: &str| {
        let config = write_config(dir.path(), "app-check", &video, 10, &format!("{}{extra}", appearance(&model)));
        let out = Command::new(BIN).args(["config", "--check"]).arg(&config).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8(out.stdout).unwrap();
        text.lines().find(|l| l.starts_with("appearance: ")).expect("an appearance line").to_string()
    };
    // the test model carries no vibe.max_cosine: the tracker's default
    let default = vibe_edge::track::ViBeConfig::default().max_cosine;
    let line = check("");
    assert!(
        line.contains("(person; 32 floats; max cosine")
            && line.contains(&format!("{default} from the tracker's default")),
        "{line}"
    );
    // the configuration's override wins
    let line = check("max_cosine = 0.35\n");
    assert!(line.contains("max cosine 0.35 from appearance.max_cosine of") && line.contains("edge.toml"), "{line}");
}
