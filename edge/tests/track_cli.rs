//! `vibe-edge track` as a user meets it: help, a run over a small file, a malformed file.

#[path = "common/walkers.rs"]
mod walkers;

use std::process::Command;

use walkers::two_walkers;

use vibe_shared::formats::mot::{read_mot, MotKind};

fn vibe_edge() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vibe-edge"))
}

#[test]
fn help_describes_the_command() {
    let out = vibe_edge().args(["track", "--help"]).output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for word in ["--detections", "--out", "--tracker", "--interpolate", "--online", "sort", "iou", "byte-track"] {
        assert!(text.contains(word), "{word} missing from:\n{text}");
    }
    let top = vibe_edge().arg("--help").output().unwrap();
    assert!(String::from_utf8_lossy(&top.stdout).contains("track"));
}

#[test]
fn tracks_a_file_with_every_tracker() {
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    std::fs::write(&det, two_walkers()).unwrap();
    for tracker in ["vibe", "sort", "iou", "byte-track"] {
        let out_path = dir.path().join(format!("{tracker}.txt"));
        let out = vibe_edge()
            .args(["track", "--detections"])
            .arg(&det)
            .arg("--out")
            .arg(&out_path)
            .args(["--tracker", tracker, "--interpolate", "5"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{tracker}: {stderr}");
        assert!(stderr.contains("tracked 20 frames, 40 detections: 2 tracks"), "{tracker}: {stderr}");
        let rows = read_mot(&out_path, MotKind::Tracks).unwrap();
        let mut ids: Vec<i64> = rows.iter().map(|r| r.id).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), 2, "{tracker}");
        assert_eq!(rows.len(), 40, "{tracker}: every detection reported (backfilled)");
    }
}

#[test]
fn a_malformed_line_names_the_file_and_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    std::fs::write(&det, "1,-1,10,20,30,40,0.9\n2,-1,10,20,-30,40,0.9\n").unwrap();
    let out = vibe_edge()
        .args(["track", "--detections"])
        .arg(&det)
        .arg("--out")
        .arg(dir.path().join("t.txt"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains(&format!("{}:2: field `w`", det.display())), "{stderr}");
    assert!(!dir.path().join("t.txt").exists());
    let missing =
        vibe_edge().args(["track", "--detections", "/nonexistent/det.txt", "--out", "/tmp/x.txt"]).output().unwrap();
    assert_eq!(missing.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/det.txt"));
}

#[test]
fn the_frame_rate_comes_from_fps_or_a_seqinfo_beside_the_detections() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("SEQ");
    std::fs::create_dir_all(seq.join("det")).unwrap();
    let det = seq.join("det/det.txt");
    std::fs::write(&det, two_walkers()).unwrap();
    let run = |extra: &[&str]| {
        let out = vibe_edge()
            .args(["track", "--detections"])
            .arg(&det)
            .arg("--out")
            .arg(dir.path().join("t.txt"))
            .args(extra)
            .output()
            .unwrap();
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let (code, err) = run(&[]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("frame rate: 15 Hz (default; pass --fps"), "{err}");
    std::fs::write(seq.join("seqinfo.ini"), "[Sequence]\nname=SEQ\nframeRate=7\nseqLength=20\n").unwrap();
    let (code, err) = run(&[]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("frame rate: 7 Hz (") && err.contains("seqinfo.ini)"), "{err}");
    let (code, err) = run(&["--fps", "30"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("frame rate: 30 Hz (--fps)"), "{err}");
    // a bad frameRate names the file, the line and the key
    std::fs::write(seq.join("seqinfo.ini"), "[Sequence]\nframeRate=fast\n").unwrap();
    let (code, err) = run(&[]);
    assert_ne!(code, Some(0), "{err}");
    assert!(err.contains("seqinfo.ini") && err.contains('2') && err.contains("frameRate"), "{err}");
}

/// `--compensate` estimates the camera's motion from `--video` (here a real still camera: the
/// tracks stay as they are without it), needs the video, and refuses the ground plane.
#[test]
fn compensate_reads_the_video_and_refuses_what_it_cannot_do() {
    let name = "compensate_reads_the_video_and_refuses_what_it_cannot_do";
    let seq = "data/mot15/train/TUD-Campus";
    let (Some(video), Some(det)) = (
        vibe_shared::testdata::require(&format!("{seq}/TUD-Campus.mp4"), name),
        vibe_shared::testdata::require(&format!("{seq}/det/det.txt"), name),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&std::ffi::OsStr], out: &str| {
        let mut c = vibe_edge();
        c.args(["track", "--detections"]).arg(&det).arg("--out").arg(dir.path().join(out)).args(extra);
        c.output().unwrap()
    };
    let plain = run(&[], "plain.txt");
    assert!(plain.status.success(), "{}", String::from_utf8_lossy(&plain.stderr));
    let o = run(&["--video".as_ref(), video.as_os_str(), "--compensate".as_ref()], "comp.txt");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("camera motion: estimated for 70 of 70 frame pairs"), "{stderr}");
    let rows = |f: &str| read_mot(&dir.path().join(f), MotKind::Tracks).unwrap().len();
    assert!(rows("comp.txt").abs_diff(rows("plain.txt")) <= rows("plain.txt") / 50, "a still camera changes little");
    // without the video: the argument parser says what is missing
    let o = run(&["--compensate".as_ref()], "x.txt");
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--video"));
    // the video alone does nothing: said, not ignored
    let o = run(&["--video".as_ref(), video.as_os_str()], "x.txt");
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--compensate"));
    // on the ground plane: an error naming the camera file
    let cam = dir.path().join("camera.toml");
    std::fs::write(&cam, "not read").unwrap();
    let o = run(
        &["--video".as_ref(), video.as_os_str(), "--compensate".as_ref(), "--camera".as_ref(), cam.as_os_str()],
        "x.txt",
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("camera.toml") && stderr.contains("image space"), "{stderr}");
}

#[test]
fn oc_sort_is_offered_and_tracks_a_file() {
    let help = String::from_utf8_lossy(&vibe_edge().args(["track", "--help"]).output().unwrap().stdout).to_string();
    assert!(help.contains("oc-sort"), "{help}");
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    std::fs::write(&det, two_walkers()).unwrap();
    let out_path = dir.path().join("oc.txt");
    let out = vibe_edge()
        .args(["track", "--detections"])
        .arg(&det)
        .arg("--out")
        .arg(&out_path)
        .args(["--tracker", "oc-sort"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && stderr.contains("2 tracks"), "{stderr}");
}
