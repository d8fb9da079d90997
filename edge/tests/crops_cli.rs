//! `vibe-edge crops` end to end, and the frame mapping it relies on (video frame n = MOT frame
//! n + 1) checked against the ground truth of the real sequences.

use std::path::Path;
use std::process::Command;

use opencv::core::{Mat, Size};
use opencv::imgproc;
use opencv::prelude::*;

use vibe_edge::appearance::cut_crop;
use vibe_edge::source::{FrameSource, VideoSource};
use vibe_shared::formats::crops::{read_crops, CropFamily};
use vibe_shared::formats::mot::{read_mot, MotKind};
use vibe_shared::testdata::require;

fn vibe_edge() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vibe-edge"))
}

/// Frames of `video`, grey and halved.
fn grey_frames(video: &Path, max: usize) -> Vec<Mat> {
    let mut source = VideoSource::open(video).unwrap();
    let mut out = Vec::new();
    let mut frame = Mat::default();
    while out.len() < max && source.next_frame(&mut frame).unwrap().is_some() {
        let mut grey = Mat::default();
        imgproc::cvt_color_def(&frame, &mut grey, imgproc::COLOR_BGR2GRAY).unwrap();
        let mut half = Mat::default();
        imgproc::resize(&grey, &mut half, Size::new(grey.cols() / 2, grey.rows() / 2), 0.0, 0.0, imgproc::INTER_AREA)
            .unwrap();
        out.push(half);
    }
    out
}

/// Grey halved frames of a static camera and their per-pixel median (the background).
struct Background {
    frames: Vec<Vec<u8>>,
    median: Vec<u8>,
    w: usize,
    h: usize,
}

impl Background {
    fn of(video: &Path) -> Self {
        let frames = grey_frames(video, 2000);
        let (w, h) = (frames[0].cols() as usize, frames[0].rows() as usize);
        let mut median = vec![0u8; w * h];
        {
            let bytes: Vec<&[u8]> = frames.iter().map(|m| m.data_bytes().unwrap()).collect();
            let mut column = vec![0u8; bytes.len()];
            for (p, m) in median.iter_mut().enumerate() {
                for (c, b) in column.iter_mut().zip(&bytes) {
                    *c = b[p];
                }
                let mid = column.len() / 2;
                *m = *column.select_nth_unstable(mid).1;
            }
        }
        let frames = frames.iter().map(|m| m.data_bytes().unwrap().to_vec()).collect();
        Self { frames, median, w, h }
    }

    /// Whether full-resolution pixel (x, y) of video frame `f` is foreground (more than 25 grey
    /// levels from the background); `None` outside the image.
    fn fg(&self, f: usize, x: i64, y: i64) -> Option<bool> {
        let (x, y) = (x.div_euclid(2), y.div_euclid(2));
        if x < 0 || y < 0 || x as usize >= self.w || y as usize >= self.h {
            return None;
        }
        let p = y as usize * self.w + x as usize;
        let v = *self.frames.get(f)?.get(p)?;
        Some(v.abs_diff(self.median[p]) > 25)
    }
}

/// How far the moving foreground is ahead of the gt boxes, in frames, when MOT frame `f` is
/// shown as video frame `f − 1 + offset`: for every gt box whose identity is also in the frames
/// before and after, the foreground centroid in the box grown by a quarter minus the box
/// centre, along the box's velocity (Σ projection / Σ speed over boxes). Near 0 when the mapping
/// is right; a video one frame late reads about +1.
fn lead_frames(bg: &Background, gt: &Path, offset: i64) -> f64 {
    let rows: Vec<_> = read_mot(gt, MotKind::Tracks).unwrap().into_iter().filter(|r| r.score >= 1.0).collect();
    let centres: std::collections::HashMap<(i64, u32), (f64, f64)> =
        rows.iter().map(|r| ((r.id, r.frame), (r.bbox.x + r.bbox.w / 2.0, r.bbox.y + r.bbox.h / 2.0))).collect();
    let centre = |id: i64, f: u32| centres.get(&(id, f)).copied();
    let (mut proj, mut speed) = (0.0, 0.0);
    for r in &rows {
        let vf = i64::from(r.frame) - 1 + offset;
        if vf < 0 {
            continue;
        }
        let (Some(a), Some(b)) = (centre(r.id, r.frame.wrapping_sub(1)), centre(r.id, r.frame + 1)) else { continue };
        let v = ((b.0 - a.0) / 2.0, (b.1 - a.1) / 2.0);
        let s = v.0.hypot(v.1);
        if s < 0.5 {
            continue;
        }
        let bb = r.bbox;
        let (cx, cy) = (bb.x + bb.w / 2.0, bb.y + bb.h / 2.0);
        let (mx, my) = (bb.w / 4.0, bb.h / 4.0);
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
        for y in (bb.y - my) as i64..=(bb.y + bb.h + my) as i64 {
            for x in (bb.x - mx) as i64..=(bb.x + bb.w + mx) as i64 {
                if bg.fg(vf as usize, x, y) == Some(true) {
                    sx += x as f64 + 0.5;
                    sy += y as f64 + 0.5;
                    n += 1.0;
                }
            }
        }
        if n < 50.0 {
            continue;
        }
        let d = (sx / n - cx, sy / n - cy);
        proj += (d.0 * v.0 + d.1 * v.1) / s;
        speed += s;
    }
    proj / speed
}

fn check_mapping(video: &str, gt: &str, name: &str) {
    let (Some(video), Some(gt)) = (require(video, name), require(gt, name)) else { return };
    let bg = Background::of(&video);
    let offsets = [-2i64, -1, 0, 1, 2];
    let lead: Vec<f64> = offsets.iter().map(|&k| lead_frames(&bg, &gt, k)).collect();
    // least-squares line lead = a + b·offset; the gt fits the video best where it crosses 0
    let n = offsets.len() as f64;
    let mx = offsets.iter().sum::<i64>() as f64 / n;
    let my = lead.iter().sum::<f64>() / n;
    let sxy: f64 = offsets.iter().zip(&lead).map(|(&x, y)| (x as f64 - mx) * (y - my)).sum();
    let sxx: f64 = offsets.iter().map(|&x| (x as f64 - mx).powi(2)).sum();
    let slope = sxy / sxx;
    let crossing = mx - my / slope;
    eprintln!(
        "{name}: foreground ahead of the gt boxes by {lead:.2?} frames at video offsets {offsets:?}; slope {slope:.2}/frame, best offset {crossing:+.2} frames"
    );
    // the measure responds to a shift of the video, and the best offset is nearer 0 than ±1
    // (the measure itself reads about +0.2 on PETS09-S2L1, whose mapping is known)
    assert!(slope > 0.2, "{name}: the measure does not see a shift ({lead:?})");
    assert!(crossing.abs() < 0.75, "{name}: the gt fits video frame n {crossing:+.2}, not n (MOT frame n + 1)");
}

#[test]
fn tud_campus_video_frame_n_is_mot_frame_n_plus_1() {
    check_mapping(
        "data/mot15/train/TUD-Campus/TUD-Campus.mp4",
        "data/mot15/train/TUD-Campus/gt/gt.txt",
        "tud_campus_video_frame_n_is_mot_frame_n_plus_1",
    );
}

#[test]
fn tud_stadtmitte_video_frame_n_is_mot_frame_n_plus_1() {
    check_mapping(
        "data/mot15/train/TUD-Stadtmitte/TUD-Stadtmitte.mp4",
        "data/mot15/train/TUD-Stadtmitte/gt/gt.txt",
        "tud_stadtmitte_video_frame_n_is_mot_frame_n_plus_1",
    );
}

#[test]
fn pets_video_frame_n_is_mot_frame_n_plus_1() {
    check_mapping(
        "data/video/vtest.avi",
        "data/mot15/train/PETS09-S2L1/gt/gt.txt",
        "pets_video_frame_n_is_mot_frame_n_plus_1",
    );
}

#[test]
fn crops_of_tud_campus_read_back_with_their_pixels() {
    let name = "crops_of_tud_campus_read_back_with_their_pixels";
    let seq = "data/mot15/train/TUD-Campus";
    let (Some(video), Some(det), Some(gt)) = (
        require(&format!("{seq}/TUD-Campus.mp4"), name),
        require(&format!("{seq}/det/det.txt"), name),
        require(&format!("{seq}/gt/gt.txt"), name),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("crops");
    let run = vibe_edge()
        .args(["crops", "--video"])
        .arg(&video)
        .arg("--detections")
        .arg(&det)
        .arg("--gt")
        .arg(&gt)
        .arg("--out")
        .arg(&out)
        .args(["--max-frames", "30", "--min-score", "0.5"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    let set = read_crops(&out).unwrap();
    assert_eq!(set.manifest.frames, 30);
    let sheet = opencv::imgcodecs::imread(out.join("contact_sheet.jpg"), opencv::imgcodecs::IMREAD_COLOR).unwrap();
    assert_eq!(sheet.cols(), 8 * 128);
    assert!(sheet.rows() >= 128 && sheet.rows() % 128 == 0, "{}", sheet.rows());
    let dets = read_mot(&det, MotKind::Detections).unwrap();
    let rows = &set.rows;
    assert!(!rows.is_empty());
    assert!(rows.iter().all(|r| r.frame <= 30 && r.score >= 0.5 && r.family == CropFamily::Person));
    // every row is one of the file's detections
    for r in rows {
        assert!(dets.iter().any(|d| d.frame == r.frame && d.bbox == r.bbox), "{r:?}");
    }
    // ground truth: most crops of these clear, large detections have an identity, and a
    // tracklet keeps mostly one
    let with_gt = rows.iter().filter(|r| r.gt_id.is_some()).count();
    assert!(with_gt * 10 >= rows.len() * 7, "{with_gt} of {}", rows.len());
    // the pixels are the crops of the video frames: cut frame 10's crops again and compare
    let mut source = VideoSource::open(&video).unwrap();
    let mut frame = Mat::default();
    for _ in 0..10 {
        source.next_frame(&mut frame).unwrap().unwrap();
    }
    let p = CropFamily::Person;
    let mut again = vec![0u8; p.crop_bytes()];
    let mut checked = 0;
    for r in rows.iter().filter(|r| r.frame == 10) {
        cut_crop(&frame, &r.bbox, p, &mut again).unwrap();
        assert_eq!(set.crop(p, r.index as usize).unwrap(), &again[..], "{r:?}");
        checked += 1;
    }
    assert!(checked > 0);
    // without --gt every gt_id is -1
    let out2 = dir.path().join("nogt");
    let run = vibe_edge()
        .args(["crops", "--video"])
        .arg(&video)
        .arg("--detections")
        .arg(&det)
        .arg("--out")
        .arg(&out2)
        .args(["--max-frames", "5"])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(read_crops(&out2).unwrap().rows.iter().all(|r| r.gt_id.is_none()));
}

#[test]
fn a_bad_detection_line_is_reported_with_file_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    std::fs::write(&det, "1,-1,10,10,20,40,0.9,-1,-1,-1\n2,-1,10,10,-5,40,0.9,-1,-1,-1\n").unwrap();
    let run = vibe_edge()
        .args(["crops", "--video", "/nonexistent.mp4", "--detections"])
        .arg(&det)
        .arg("--out")
        .arg(dir.path().join("c"))
        .output()
        .unwrap();
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains(&format!("{}:2: field `w`", det.display())), "{stderr}");
}

#[test]
fn a_video_shorter_than_the_detections_is_reported() {
    let name = "a_video_shorter_than_the_detections_is_reported";
    let Some(video) = require("data/mot15/train/TUD-Campus/TUD-Campus.mp4", name) else { return };
    let dir = tempfile::tempdir().unwrap();
    let det = dir.path().join("det.txt");
    let rows = ["1,-1,10,10,20,40,0.9", "2,-1,11,10,20,40,0.9", "500,-1,11,10,20,40,0.9", "501,-1,11,10,20,40,0.9"];
    std::fs::write(&det, rows.join("\n")).unwrap();
    let out = dir.path().join("c");
    let run = vibe_edge()
        .arg("crops")
        .arg("--video")
        .arg(&video)
        .arg("--detections")
        .arg(&det)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(stderr.contains("ended after 71 frames but tracklets go on to frame 501"), "{stderr}");
    let set = read_crops(&out).unwrap();
    assert_eq!(set.rows.iter().map(|r| r.frame).collect::<Vec<_>>(), [1, 2]);
    assert_eq!(set.rows[0].tracklet, set.rows[1].tracklet);
}
