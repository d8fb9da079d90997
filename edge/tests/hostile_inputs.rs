//! The hostile-but-honest probe of `vibe-edge`, kept: huge frame numbers, rates that are not
//! rates, device nodes, FIFOs, links, directories and inputs as outputs, a file-size limit that
//! cuts a write short, closed and full standard outputs, a truncated video, two runs on one
//! export folder. Each answers with one clear line and leaves no torn or replaced file.

#[path = "common/run.rs"]
#[allow(dead_code)]
mod run_common;
#[path = "common/walkers.rs"]
mod walkers;

use std::fmt::Write as _;
use std::os::unix::process::CommandExt as _;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use vibe_shared::formats::mot::{read_mot, read_mot_or_empty, MotKind};
use walkers::two_walkers;

fn vibe_edge() -> Command {
    Command::new(run_common::BIN)
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The one `error:` line of a failed command, asserting there is exactly one and no panic.
fn one_error_line(out: &Output) -> String {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    lines[0].to_string()
}

/// Runs `cmd` to completion, failing the test (not hanging it) after `limit`.
fn output_within(cmd: &mut Command, limit: Duration) -> Output {
    let mut child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("spawn");
    let started = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if started.elapsed() > limit {
            let _ = child.kill();
            panic!("still running after {limit:?}: a hang");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("output")
}

fn track(det: &Path, out: &Path, extra: &[&str]) -> Output {
    vibe_edge().arg("track").arg("--detections").arg(det).arg("--out").arg(out).args(extra).output().unwrap()
}

/// Files in `dir` (names), to show no temporary file was left behind.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

#[test]
fn a_frame_number_of_four_billion_does_not_hang_track() {
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    let mut text = two_walkers();
    text.push_str("4294967295,-1,10,10,40,100,0.9,-1,-1,-1\n");
    std::fs::write(&det, text).unwrap();
    for tracker in ["vibe", "sort", "iou", "deep-sort"] {
        let out_path = dir.path().join(format!("{tracker}.txt"));
        let out = output_within(
            vibe_edge()
                .arg("track")
                .arg("--detections")
                .arg(&det)
                .arg("--out")
                .arg(&out_path)
                .args(["--tracker", tracker]),
            Duration::from_secs(60),
        );
        assert!(out.status.success(), "{tracker}: {}", stderr(&out));
        let rows = read_mot(&out_path, MotKind::Tracks).unwrap();
        assert!(rows.iter().all(|r| r.frame <= 20), "{tracker}: the lone far detection is never confirmed");
        assert_eq!(rows.len(), 40, "{tracker}: both walkers tracked as before");
    }
}

#[test]
fn fps_that_is_not_a_frame_rate_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    std::fs::write(&det, two_walkers()).unwrap();
    for fps in ["0", "1e-30", "NaN", "-15", "inf", "1e9"] {
        let out = track(&det, &dir.path().join("t.txt"), &[&format!("--fps={fps}")]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "--fps {fps}: {err}");
        assert!(err.contains("--fps") && err.contains("frame rate between 0.1 and 1000"), "--fps {fps}: {err}");
        assert!(!dir.path().join("t.txt").exists(), "--fps {fps}");
    }
}

#[test]
fn outputs_that_are_not_regular_files_are_refused_and_kept() {
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    std::fs::write(&det, two_walkers()).unwrap();
    // a FIFO, a directory: refused, still what they were
    let fifo = dir.path().join("fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo on a path this test owns.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
    let sub = dir.path().join("sub");
    std::fs::create_dir(&sub).unwrap();
    for (target, what) in [(&fifo, "a FIFO"), (&sub, "a directory")] {
        let line = one_error_line(&track(&det, target, &[]));
        assert!(line.contains(&format!("is {what}, not a regular file; refusing to replace it")), "{line}");
    }
    use std::os::unix::fs::FileTypeExt as _;
    assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
    assert!(sub.is_dir());
    // a device: refused before anything is written
    let line = one_error_line(&track(&det, Path::new("/dev/null"), &[]));
    assert!(line.contains("/dev/null: is a character device"), "{line}");
    assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device());
}

#[test]
fn a_link_is_followed_and_kept() {
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    std::fs::write(&det, two_walkers()).unwrap();
    let real = dir.path().join("real.txt");
    std::fs::write(&real, "old").unwrap();
    let link = dir.path().join("link.txt");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    let out = track(&det, &link, &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink(), "the link was replaced by a file");
    assert_eq!(read_mot(&real, MotKind::Tracks).unwrap().len(), 40);
}

#[test]
fn an_output_that_is_an_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    std::fs::write(&det, two_walkers()).unwrap();
    let same = dir.path().join(".").join("det.txt");
    let line = one_error_line(&track(&det, &same, &[]));
    assert!(line.contains("is also an input"), "{line}");
    assert_eq!(std::fs::read_to_string(&det).unwrap(), two_walkers(), "the input was changed");
}

#[test]
fn a_write_cut_short_leaves_the_previous_file_whole() {
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    // enough rows that the output is far beyond the 4 KiB file-size limit below
    let mut text = String::new();
    for f in 1..=200 {
        for k in 0..4 {
            writeln!(text, "{f},-1,{},{},40,100,0.9,-1,-1,-1", 50 + 200 * k + f, 100 + 50 * k).unwrap();
        }
    }
    std::fs::write(&det, text).unwrap();
    let out_path = dir.path().join("tracks.txt");
    let before = "1,1,10,10,20,40,1,-1,-1,-1\n";
    std::fs::write(&out_path, before).unwrap();
    let mut cmd = vibe_edge();
    cmd.arg("track").arg("--detections").arg(&det).arg("--out").arg(&out_path);
    // SAFETY: setrlimit and signal are async-signal-safe; the child then execs vibe-edge.
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit { rlim_cur: 4096, rlim_max: 4096 };
            libc::setrlimit(libc::RLIMIT_FSIZE, &limit);
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN); // EFBIG instead of a kill, as a full disk
            Ok(())
        });
    }
    let out = cmd.output().unwrap();
    let line = one_error_line(&out);
    assert!(line.contains("tracks.txt") && line.contains("cannot write"), "{line}");
    assert_eq!(std::fs::read_to_string(&out_path).unwrap(), before, "the previous file was torn or replaced");
    assert_eq!(names(dir.path()), ["det.txt", "tracks.txt"], "a temporary file was left behind");
}

#[test]
fn a_quiet_street_is_a_valid_empty_output() {
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    std::fs::write(&det, "").unwrap();
    let out_path = dir.path().join("tracks.txt");
    let out = track(&det, &out_path, &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("warning: no confirmed track"), "{}", stderr(&out));
    assert_eq!(read_mot_or_empty(&out_path, MotKind::Tracks).unwrap(), []);
}

#[test]
fn identical_repeated_rows_are_one_object() {
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    std::fs::write(&det, two_walkers().repeat(2)).unwrap();
    let out_path = dir.path().join("tracks.txt");
    let out = track(&det, &out_path, &[]);
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("40 rows repeat an earlier row exactly"), "{err}");
    assert!(err.contains(": 2 tracks"), "{err}");
}

#[test]
fn closed_and_full_stdout_never_panic() {
    // full: one line, exit 1
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let out = vibe_edge().args(["config", "--example"]).stdout(full).output().unwrap();
    let line = one_error_line(&out);
    assert!(line.contains("cannot write to standard output"), "{line}");
    // closed (the reader went away, as `| head -c 1` does): quiet, exit 0
    for args in [&["config", "--example"][..], &["--help"][..]] {
        let mut child = vibe_edge().args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        assert!(!stderr(&out).contains("panicked"), "{args:?}: {}", stderr(&out));
        assert!(out.status.success() || out.status.code().is_none(), "{args:?}: {:?}", out.status);
    }
}

#[test]
fn config_check_names_a_missing_video_or_camera() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("edge.toml");
    // a model file that exists (only its presence is checked before the video and the camera)
    std::fs::write(dir.path().join("m.onnx"), "x").unwrap();
    let export = "[detector]\nmodel = \"m.onnx\"\n[export]\ntrajectories = false\nmot = true\n";
    std::fs::write(&path, format!("[source]\nvideo = \"missing.avi\"\n{export}")).unwrap();
    let line = one_error_line(&vibe_edge().args(["config", "--check"]).arg(&path).output().unwrap());
    assert!(line.contains("source.video") && line.contains("missing.avi") && line.contains("not found"), "{line}");
    std::fs::write(dir.path().join("v.avi"), "x").unwrap();
    std::fs::write(&path, format!("[source]\nvideo = \"v.avi\"\n[tracker]\ncamera = \"nocam.toml\"\n{export}"))
        .unwrap();
    let line = one_error_line(&vibe_edge().args(["config", "--check"]).arg(&path).output().unwrap());
    assert!(line.contains("tracker.camera") && line.contains("nocam.toml"), "{line}");
}

#[test]
fn a_second_run_on_one_export_folder_fails_at_once_naming_the_holder() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("v.avi");
    std::fs::write(&video, "x").unwrap();
    let config = dir.path().join("edge.toml");
    std::fs::write(
        &config,
        "[source]\nvideo = \"v.avi\"\n[export]\ndir = \"out\"\ntrajectories = false\nmot = true\n[metrics]\nport = 0\n",
    )
    .unwrap();
    let held = vibe_edge::export::ExportLock::acquire(&dir.path().join("out")).unwrap();
    let out = output_within(vibe_edge().arg("run").arg("--config").arg(&config), Duration::from_secs(30));
    let line = one_error_line(&out);
    assert!(
        line.contains("is in use by another vibe-edge run") && line.contains(&format!("pid {}", std::process::id())),
        "{line}"
    );
    drop(held);
    // released: the next holder gets it
    vibe_edge::export::ExportLock::acquire(&dir.path().join("out")).unwrap();
}

#[test]
fn run_reports_a_truncated_video_as_detect_does() {
    let Some(video) = run_common::video() else { return };
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.avi");
    let bytes = std::fs::read(&video).unwrap();
    std::fs::write(&cut, &bytes[..500_000.min(bytes.len())]).unwrap();
    let detect = vibe_edge()
        .args(["detect", "--video"])
        .arg(&cut)
        .arg("--out")
        .arg(dir.path().join("det.txt"))
        .output()
        .unwrap();
    let detect_line = one_error_line(&detect);
    assert!(detect_line.contains("decoding stopped after frame"), "{detect_line}");
    let config = run_common::write_config(dir.path(), "truncated", &cut, 0, "");
    let out = run_common::run_with(&config, &[], &[]);
    let line = one_error_line(&out);
    assert!(line.contains("decoding stopped after frame") && line.contains("truncated or corrupt"), "{line}");
    // the same count as detect, and the good frames' rows were exported
    let good = |l: &str| l.split("after frame ").nth(1).and_then(|r| r.split(' ').next()).map(str::to_string);
    assert_eq!(good(&line), good(&detect_line), "run: {line}\ndetect: {detect_line}");
    let exported: usize = std::fs::read_dir(dir.path().join("out"))
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.path().extension().is_some_and(|x| x == "csv"))
        .map(|e| std::fs::read_to_string(e.path()).unwrap().lines().count())
        .sum();
    assert!(exported > 1, "no row exported before the truncation");
}
