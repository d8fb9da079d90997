//! Process mode under faults: `vibe-edge run --processes` on a clip of vtest.avi, `kill -9` of
//! each stage process in turn (exporter, tracker, detector, source) while it runs; the
//! supervisor restarts each one (iceoryx2 dead-node cleanup lets it reconnect). Every row that
//! was acknowledged before each kill must be in the final file, byte for byte, and no
//! (track, frame) row may be written twice (the trajectory reader rejects duplicates). What was
//! in flight at a kill may be missing: the test prints how many rows an uninterrupted run of the
//! same clip has beside the faulted one.

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use vibe_edge::export::{read_watermark, PARTIAL};
use vibe_shared::formats::trajectory::read_trajectories;

#[path = "common/run.rs"]
#[allow(dead_code)]
mod run_common;
use run_common::CAMERA;

const BIN: &str = env!("CARGO_BIN_EXE_vibe-edge");
const FRAMES: u64 = 300;

fn inputs() -> Option<(PathBuf, PathBuf)> {
    let shared = vibe_shared::testdata::shared_dir();
    let (video, model) = (shared.join("data/video/vtest.avi"), shared.join("models/yolox_nano.onnx"));
    if video.is_file() && model.is_file() {
        return Some((video, model));
    }
    assert!(!vibe_shared::testdata::in_ci(), "{} or {} is missing", video.display(), model.display());
    eprintln!("skipped: {} or the model is missing", video.display());
    None
}

fn write_config(dir: &Path, tag: &str, video: &Path, model: &Path) -> PathBuf {
    std::fs::write(dir.join("cam.toml"), CAMERA).unwrap();
    let text = format!(
        "[source]\nvideo = {:?}\nmax_frames = {FRAMES}\n[detector]\nmodel = {:?}\n[tracker]\ncamera = \"cam.toml\"\n\
         [export]\ndir = \"out\"\nfsync_interval_ms = 100\n[metrics]\nport = 0\n\
         [pipeline]\nmode = \"processes\"\nservice_prefix = \"vibe/test/{tag}-{}\"\nstall_timeout_ms = 1000\n",
        video.display().to_string(),
        model.display().to_string(),
        std::process::id()
    );
    let path = dir.join("edge.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The committed bytes of the open hour's CSV.
fn acked_prefix(out: &Path) -> Vec<u8> {
    let Some(wm) = read_watermark(out) else { return Vec::new() };
    let partial = std::fs::read_dir(out)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.to_string_lossy().ends_with(&format!(".csv{PARTIAL}")));
    match partial {
        Some(p) => std::fs::read(&p).unwrap()[..wm.csv_len as usize].to_vec(),
        None => Vec::new(),
    }
}

fn final_csv(out: &Path) -> PathBuf {
    std::fs::read_dir(out)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "csv"))
        .expect("a completed CSV")
}

#[test]
fn kill_9_each_stage_in_turn_loses_no_acknowledged_row() {
    let Some((video, model)) = inputs() else { return };
    // the uninterrupted run, for the count of rows lost in flight
    let clean = tempfile::tempdir().unwrap();
    let cfg = write_config(clean.path(), "fault-clean", &video, &model);
    let out = Command::new(BIN).arg("run").arg("--config").arg(&cfg).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let clean_rows = read_trajectories(&final_csv(&clean.path().join("out"))).unwrap().rows.len();

    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(dir.path(), "fault", &video, &model);
    let out_dir = dir.path().join("out");
    let mut child = Command::new(BIN)
        .arg("run")
        .arg("--config")
        .arg(&cfg)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let pids: Arc<Mutex<HashMap<String, Vec<u32>>>> = Arc::default();
    let log: Arc<Mutex<String>> = Arc::default();
    let (p2, l2) = (Arc::clone(&pids), Arc::clone(&log));
    let stderr = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(rest) = line.strip_prefix("supervisor: ") {
                if let Some((name, pid)) = rest.split_once(" started, pid ") {
                    p2.lock().unwrap().entry(name.to_string()).or_default().push(pid.trim().parse().unwrap());
                }
            }
            let mut l = l2.lock().unwrap();
            l.push_str(&line);
            l.push('\n');
        }
    });
    let deadline = Instant::now() + Duration::from_secs(240);
    let mut prefixes = Vec::new();
    for (stage, at) in [("exporter", 40u64), ("tracker", 90), ("detector", 140), ("source", 190)] {
        while !read_watermark(&out_dir).is_some_and(|c| c.frame >= at && c.rows > 0) {
            assert!(Instant::now() < deadline, "no progress to frame {at}:\n{}", log.lock().unwrap());
            assert!(child.try_wait().unwrap().is_none(), "ended early:\n{}", log.lock().unwrap());
            std::thread::sleep(Duration::from_millis(10));
        }
        let pid = *pids.lock().unwrap()[stage].last().unwrap();
        let starts = pids.lock().unwrap()[stage].len();
        // SAFETY: kill(2) on a process of this test's own child tree.
        assert_eq!(unsafe { libc::kill(pid as i32, libc::SIGKILL) }, 0, "kill -9 {stage} ({pid})");
        prefixes.push((stage, acked_prefix(&out_dir)));
        while pids.lock().unwrap()[stage].len() == starts {
            assert!(Instant::now() < deadline, "{stage} was not restarted:\n{}", log.lock().unwrap());
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            assert!(status.success(), "{}", log.lock().unwrap());
            break;
        }
        assert!(Instant::now() < deadline, "did not finish:\n{}", log.lock().unwrap());
        std::thread::sleep(Duration::from_millis(50));
    }
    reader.join().unwrap();
    let log = log.lock().unwrap().clone();
    assert!(log.contains("restarts: source 1, detector 1, tracker 1, exporter 1"), "{log}");
    let csv = final_csv(&out_dir);
    let text = std::fs::read(&csv).unwrap();
    for (stage, prefix) in &prefixes {
        assert!(!prefix.is_empty(), "rows were acknowledged before the {stage} was killed");
        assert!(text.starts_with(prefix), "rows acknowledged before killing the {stage} were changed or lost");
    }
    let t = read_trajectories(&csv).expect("the output reads back: no duplicate (track, frame) rows");
    assert!(t.points().all(|p| p.frame_id as u64 <= FRAMES));
    eprintln!(
        "faulted run: {} rows; uninterrupted run: {clean_rows} rows (the difference was in flight)",
        t.rows.len()
    );
    assert!(t.rows.len() > prefixes.last().map_or(0, |p| p.1.iter().filter(|&&b| b == b'\n').count()));
}
