//! The hostile-but-honest probe of `vibe-train`, kept: outputs cut short by a file-size limit,
//! an input given twice, a device or FIFO as `--out`, a full standard output. Each answers with
//! one clear line and leaves no torn or replaced file.

use std::os::unix::process::CommandExt as _;
use std::path::Path;
use std::process::{Command, Output};

fn vibe_train() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vibe-train"))
}

fn one_error_line(out: &Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    lines[0].to_string()
}

/// A small built-in scene (3 minutes of traffic) in `dir`.
fn builtin(dir: &Path) -> std::path::PathBuf {
    let b = dir.join("builtin");
    let out = vibe_train().args(["scene", "builtin", "--minutes", "3", "--out"]).arg(&b).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    b
}

#[test]
fn prepare_cut_short_by_a_file_size_limit_leaves_the_previous_outputs_whole() {
    let dir = tempfile::tempdir().unwrap();
    let b = builtin(dir.path());
    let prepared = dir.path().join("prepared");
    let ok = vibe_train()
        .args(["prepare", "--tracks"])
        .arg(b.join("trajectories.csv"))
        .arg("--out")
        .arg(&prepared)
        .output()
        .unwrap();
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    let before = std::fs::read(prepared.join("train.csv")).unwrap();
    assert!(before.len() > 8192, "the test needs a train split larger than the limit");
    let mut cmd = vibe_train();
    cmd.args(["prepare", "--tracks"]).arg(b.join("trajectories.csv")).arg("--out").arg(&prepared);
    // SAFETY: setrlimit and signal are async-signal-safe; the child then execs vibe-train.
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit { rlim_cur: 8192, rlim_max: 8192 };
            libc::setrlimit(libc::RLIMIT_FSIZE, &limit);
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
    let line = one_error_line(&cmd.output().unwrap());
    assert!(line.contains("train.csv") && line.contains("cannot write"), "{line}");
    assert_eq!(std::fs::read(prepared.join("train.csv")).unwrap(), before, "train.csv was torn");
    let stray: Vec<_> = std::fs::read_dir(&prepared)
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(stray.is_empty(), "temporary files left: {stray:?}");
}

#[test]
fn prepare_refuses_one_file_given_twice() {
    let dir = tempfile::tempdir().unwrap();
    let b = builtin(dir.path());
    let csv = b.join("trajectories.csv");
    let out = vibe_train()
        .args(["prepare", "--tracks"])
        .arg(&csv)
        .arg(b.join(".").join("trajectories.csv"))
        .arg("--out")
        .arg(dir.path().join("prepared"))
        .output()
        .unwrap();
    let line = one_error_line(&out);
    assert!(line.contains("is given twice"), "{line}");
}

#[test]
fn scene_import_never_replaces_a_fifo() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("scene.geojson");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo on a path this test owns.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
    let map = dir.path().join("map.osm");
    std::fs::write(
        &map,
        r#"<?xml version="1.0"?>
<osm version="0.6">
  <node id="1" lat="0.0" lon="0.0"/><node id="2" lat="0.0" lon="0.0005"/>
  <node id="3" lat="0.00004" lon="0.0"/><node id="4" lat="0.00004" lon="0.0005"/>
  <way id="10"><nd ref="1"/><nd ref="2"/><tag k="type" v="line_thin"/></way>
  <way id="11"><nd ref="3"/><nd ref="4"/><tag k="type" v="line_thin"/></way>
  <relation id="100"><member type="way" ref="10" role="right"/><member type="way" ref="11" role="left"/>
    <tag k="type" v="lanelet"/><tag k="subtype" v="road"/></relation>
</osm>
"#,
    )
    .unwrap();
    let out =
        vibe_train().args(["scene", "import-lanelet2", "--map"]).arg(&map).arg("--out").arg(&fifo).output().unwrap();
    let line = one_error_line(&out);
    assert!(line.contains("is a FIFO, not a regular file; refusing to replace it"), "{line}");
    use std::os::unix::fs::FileTypeExt as _;
    assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
}

#[test]
fn a_full_stdout_is_one_line_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let b = builtin(dir.path());
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let out = vibe_train()
        .args(["calibrate", "--landmarks"])
        .arg(b.join("landmarks.csv"))
        .args(["--image-size", "1280x720", "--out"])
        .arg(dir.path().join("camera.toml"))
        .stdout(full)
        .output()
        .unwrap();
    let line = one_error_line(&out);
    assert!(line.contains("cannot write to standard output"), "{line}");
}
