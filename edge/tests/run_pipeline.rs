//! `vibe-edge run` end to end on real footage (../shared/data/video/vtest.avi): the four stages
//! as threads joined by iceoryx2, the crash-safe exporter, `--realtime` pacing, `kill -9` and
//! restart, and the configuration commands. Each test uses its own iceoryx2 service prefix
//! (with the pid) so tests running in parallel never share a service.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use vibe_edge::export::{read_watermark, PARTIAL};
use vibe_shared::formats::mot::{read_mot, MotKind};
use vibe_shared::formats::trajectory::read_trajectories;

#[path = "common/run.rs"]
mod run_common;
use run_common::{run_with, video, write_config, BIN};

fn run(config: &Path, args: &[&str]) -> Output {
    run_with(config, args, &[])
}

fn files(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == ext))
        .collect();
    v.sort();
    v
}

#[test]
fn threads_run_writes_valid_hourly_files() {
    let Some(video) = video() else { return };
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "threads", &video, 60, "");
    let out = run(&config, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("processed 60 frames"), "{stderr}");
    assert!(stderr.contains("dropped 0;"), "batch mode is lossless: {stderr}");
    let out_dir = dir.path().join("out");
    let csv = files(&out_dir, "csv");
    assert_eq!(csv.len(), 1, "one hour: {csv:?}");
    let t = read_trajectories(&csv[0]).expect("the CSV reads back (no duplicate rows)");
    assert!(t.rows.len() > 100, "{} rows", t.rows.len());
    assert!(t.points().all(|p| p.x.is_finite() && p.y.is_finite() && p.frame_id >= 1 && p.frame_id <= 60));
    // 10 fps video: 100 ms a frame
    assert!(t.points().all(|p| p.timestamp_ms == i64::from(p.frame_id - 1) * 100), "timestamps follow the frames");
    let mot = read_mot(&files(&out_dir, "txt")[0], MotKind::Tracks).unwrap();
    assert_eq!(mot.len(), t.rows.len());
    let wm = read_watermark(&out_dir).unwrap();
    assert!(wm.done && wm.rows == t.rows.len() as u64, "{wm:?}");
    assert!(!std::fs::read_dir(&out_dir).unwrap().flatten().any(|e| e.path().to_string_lossy().ends_with(PARTIAL)));
    // a second run of the same file into the same folder adds nothing (already exported)
    let again = run(&config, &[]);
    assert!(again.status.success());
    assert_eq!(read_trajectories(&csv[0]).unwrap(), t);
}

#[test]
fn realtime_paces_a_file_at_its_frame_rate() {
    let Some(video) = video() else { return };
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "realtime", &video, 30, "");
    let started = Instant::now();
    let out = run(&config, &["--realtime"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // 30 frames at 10 fps: the last is due 2.9 s after the first
    assert!(started.elapsed() >= Duration::from_millis(2900), "{:?}", started.elapsed());
}

#[test]
fn kill_9_then_restart_keeps_every_acknowledged_row_once() {
    let Some(video) = video() else { return };
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "kill", &video, 200, "");
    let out_dir = dir.path().join("out");
    let mut child = Command::new(BIN).arg("run").arg("--config").arg(&config).stderr(Stdio::null()).spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        if read_watermark(&out_dir).is_some_and(|c| c.frame >= 60 && c.rows > 0) {
            break;
        }
        assert!(Instant::now() < deadline && child.try_wait().unwrap().is_none(), "no commit before the end");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let wm = read_watermark(&out_dir).unwrap();
    assert!(!wm.done);
    let partial = std::fs::read_dir(&out_dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.to_string_lossy().ends_with(&format!(".csv{PARTIAL}")))
        .expect("the open hour");
    let acked = std::fs::read(&partial).unwrap()[..wm.csv_len as usize].to_vec();
    let acked_rows = acked.iter().filter(|&&b| b == b'\n').count() - 1;
    let out = run(&config, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let csv = files(&out_dir, "csv");
    assert_eq!(csv.len(), 1);
    let text = std::fs::read(&csv[0]).unwrap();
    assert!(text.starts_with(&acked), "the {acked_rows} acknowledged rows are kept as they were");
    let t = read_trajectories(&csv[0]).expect("no duplicate (track, frame) rows");
    assert!(t.rows.len() > acked_rows, "the restart added rows after the watermark");
    let after: Vec<_> = t.rows[acked_rows..].iter().map(|r| r.point.frame_id).collect();
    assert!(after.iter().all(|&f| u64::from(f) >= wm.frame + 2), "the restart resumed after frame {}", wm.frame);
    assert!(t.points().all(|p| p.frame_id <= 200));
}

#[test]
fn config_example_parses_and_bad_files_are_one_line() {
    let out = Command::new(BIN).args(["config", "--example"]).output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    vibe_edge::config::parse(&text, Path::new("edge.toml")).expect("the example parses");
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, text.replace("frame_buffer = 4", "frame_buffer = 4\nframe_bufer = 5")).unwrap();
    let out = Command::new(BIN).args(["config", "--check"]).arg(&bad).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("bad.toml") && err.contains("pipeline.frame_bufer") && err.contains("line"), "{err}");
    // a missing model is one line too, before any stage starts
    let cfg = dir.path().join("edge.toml");
    std::fs::write(
        &cfg,
        "[source]\nvideo = \"v.avi\"\n[detector]\nmodel = \"nope.onnx\"\n[export]\ntrajectories = false\nmot = true\n",
    )
    .unwrap();
    let out = Command::new(BIN).arg("run").arg("--config").arg(&cfg).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("nope.onnx") && err.trim().lines().count() == 1, "{err}");
}

/// Under systemd (`Type=notify`, `WatchdogSec=`): a datagram socket stands in for the service
/// manager. The run says READY=1 once, feeds the watchdog at half its timeout while healthy,
/// reports its status and says STOPPING=1 at the end.
#[test]
fn a_run_speaks_the_systemd_notify_protocol() {
    use std::os::unix::net::UnixDatagram;
    let Some(video) = video() else { return };
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "notify", &video, 30, "");
    let sock_path = dir.path().join("notify.sock");
    let sock = UnixDatagram::bind(&sock_path).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
    // systemd names the watched process: WATCHDOG_PID is the service's own pid (exec keeps it)
    let mut child = Command::new("sh")
        .arg("-c")
        .arg("WATCHDOG_PID=$$ exec \"$0\" run --config \"$1\" --realtime")
        .arg(BIN)
        .arg(&config)
        .env("NOTIFY_SOCKET", &sock_path)
        .env("WATCHDOG_USEC", "1000000")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut messages = Vec::new();
    let mut buf = [0u8; 4096];
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        if let Ok(n) = sock.recv(&mut buf) {
            messages.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        if child.try_wait().unwrap().is_some() || Instant::now() > deadline {
            break;
        }
    }
    while let Ok(n) = sock.recv(&mut buf) {
        messages.push(String::from_utf8_lossy(&buf[..n]).into_owned());
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<&str> = messages.iter().flat_map(|m| m.lines()).collect();
    let count = |l: &str| lines.iter().filter(|&&x| x == l).count();
    assert_eq!(count("READY=1"), 1, "{lines:?}");
    // 30 frames at 10 fps: about 3 s, pinged every 0.5 s
    assert!(count("WATCHDOG=1") >= 4, "{lines:?}");
    assert!(lines.iter().any(|l| l.starts_with("STATUS=") && l.contains("frames/s")), "{lines:?}");
    assert_eq!(lines.last(), Some(&"STOPPING=1"), "{lines:?}");
    let ready = lines.iter().position(|&l| l == "READY=1").unwrap();
    assert!(lines[ready..].iter().any(|l| l.starts_with("STATUS=running")), "{lines:?}");
}
