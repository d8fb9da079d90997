//! Camera-motion compensation from real pixels: TUD-Stadtmitte's video (a still camera, people
//! walking) warped frame by frame along the seeded camera path of the development protocol's
//! moving-camera variant, the global motion estimated from those pixels by
//! `vibe_edge::source::gmc` (sparse optical flow + RANSAC similarity), and the tracker run on the
//! variant's moved detections with the estimated motion, beside the exact motion and none.

use opencv::core::{Mat, Scalar, Size, BORDER_CONSTANT, CV_64F};
use opencv::prelude::*;
use vibe_edge::source::gmc::GlobalMotion;
use vibe_edge::source::VideoSource;
use vibe_edge::track::cmc::ImageMotion;
use vibe_edge::track::run::{detections_by_frame, track_detections_moving, RunOptions};
use vibe_edge::track::variants::{extent_centre, CameraMotion, CameraPath};
use vibe_edge::track::{ImageSpace, ViBeConfig};
use vibe_shared::formats::mot::{read_mot, MotKind, MotRow};
use vibe_shared::mot_metrics::{boxes, evaluate, IouMatcher, Metrics};
use vibe_shared::testdata::require;

const SEQ: &str = "data/mot15/train/TUD-Stadtmitte";
const FPS: f64 = 25.0;

/// The largest distance (pixels) between where `m` and `truth` put the corners of a `w × h` image.
fn corner_error(m: &ImageMotion, truth: &ImageMotion, w: f64, h: f64) -> f64 {
    [[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]]
        .iter()
        .map(|&p| {
            let (a, b) = (m.apply(p), truth.apply(p));
            (a[0] - b[0]).hypot(a[1] - b[1])
        })
        .fold(0.0, f64::max)
}

/// TUD-Stadtmitte's video, detections and ground truth, its last frame and the moving-camera
/// path of the development variant over it; `None` (skipped) without the reference data.
struct Sequence {
    video: std::path::PathBuf,
    det: Vec<MotRow>,
    gt: Vec<MotRow>,
    frames: u32,
    path: CameraPath,
}

fn sequence(test: &str) -> Option<Sequence> {
    let video = require(&format!("{SEQ}/TUD-Stadtmitte.mp4"), test)?;
    let det = read_mot(&require(&format!("{SEQ}/det/det.txt"), test)?, MotKind::Detections).unwrap();
    let gt = read_mot(&require(&format!("{SEQ}/gt/gt.txt"), test)?, MotKind::Tracks).unwrap();
    let frames = gt.iter().chain(&det).map(|r| r.frame).max().unwrap();
    let path = CameraPath::new(&CameraMotion::default(), FPS, frames, extent_centre(&gt));
    Some(Sequence { video, det, gt, frames, path })
}

/// Still frame `frame` as the moving camera of `path` films it at MOT frame `f`.
fn warp_to_moving(path: &CameraPath, f: u32, frame: &Mat, warped: &mut Mat) {
    // the path's map of a still frame into the moving camera's frame f: a box at the origin of
    // size 1 goes to (x, y, s, s), so p ↦ s p + (x, y)
    let a = path.apply(f, &vibe_shared::BBox::new(0.0, 0.0, 1.0, 1.0));
    let m = Mat::from_slice_2d(&[[a.w, 0.0, a.x], [0.0, a.w, a.y]]).unwrap();
    let mut m64 = Mat::default();
    m.convert_to(&mut m64, CV_64F, 1.0, 0.0).unwrap();
    let size = frame.size().unwrap();
    opencv::imgproc::warp_affine(
        frame,
        warped,
        &m64,
        Size::new(size.width, size.height),
        opencv::imgproc::INTER_LINEAR,
        BORDER_CONSTANT,
        Scalar::default(),
    )
    .unwrap();
}

#[test]
fn global_motion_from_warped_real_frames_drives_the_tracker_like_the_true_motion() {
    let Some(Sequence { video, det, gt, frames, path }) =
        sequence("global_motion_from_warped_real_frames_drives_the_tracker_like_the_true_motion")
    else {
        return;
    };

    // the still video as it is, and warped along the path: frame f (MOT) = video frame f − 1
    let mut source = VideoSource::open(&video).unwrap();
    let (mut still_gmc, mut moving_gmc) = (GlobalMotion::new(), GlobalMotion::new());
    let (mut frame, mut warped) = (Mat::default(), Mat::default());
    let (mut estimated, mut still_estimated, mut still_shift, mut errors) =
        (vec![None], vec![None], Vec::new(), Vec::new());
    let (w, h) = (source.size().0 as f64, source.size().1 as f64);
    while let Some(info) = source.read_into(&mut frame).unwrap() {
        let f = info.index as u32 + 1;
        if f > frames {
            break;
        }
        warp_to_moving(&path, f, &frame, &mut warped);
        let still_est = still_gmc.next(&frame).unwrap();
        if let Some(m) = still_est {
            still_shift.push(corner_error(&m, &ImageMotion::IDENTITY, w, h));
        }
        still_estimated.push(still_est);
        let est = moving_gmc.next(&warped).unwrap();
        if let (Some(e), Some(t)) = (est, path.motion(f)) {
            errors.push(corner_error(&e, &t, w, h));
        }
        estimated.push(est);
    }
    let q = |v: &mut Vec<f64>, p: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * p).round() as usize]
    };
    let n = errors.len();
    let (med, p95) = (q(&mut errors, 0.5), q(&mut errors, 0.95));
    let still = q(&mut still_shift, 0.95);
    println!("{n} frame pairs: corner error of the estimated motion median {med:.2} px, p95 {p95:.2} px; still video p95 {still:.2} px");
    assert!(n as u32 + 2 >= frames, "an estimate for almost every frame: {n} of {}", frames - 1);
    assert!(med < 1.0 && p95 < 3.0, "median {med:.2} px, p95 {p95:.2} px");
    assert!(still < 1.0, "the still camera moves {still:.2} px (p95)");

    // the tracker on the moved detections: no compensation, the estimate, the truth
    let opts = RunOptions { vibe: ViBeConfig { frame_rate: FPS, ..ViBeConfig::default() }, ..RunOptions::default() };
    let idf1 = |det: &[MotRow], gt: &[MotRow], motion: &[Option<ImageMotion>]| {
        let tracks = track_detections_moving(&detections_by_frame(det), &opts, ImageSpace, motion, |_, _| {});
        let hyp: Vec<MotRow> = tracks.iter().map(MotRow::from_track).collect();
        let c = evaluate(&IouMatcher::MOTCHALLENGE, &boxes(gt, Some(1.0)), &boxes(&hyp, None)).unwrap();
        100.0 * Metrics::from_counts(&c).idf1
    };
    let (d, g) = (path.apply_rows(&det), path.apply_rows(&gt));
    let (none, est, truth) = (idf1(&d, &g, &[]), idf1(&d, &g, &estimated), idf1(&d, &g, &path.motions()));
    let (still_none, still_est) = (idf1(&det, &gt, &[]), idf1(&det, &gt, &still_estimated));
    println!("TUD-Stadtmitte, moving variant, IDF1: no compensation {none:.1}, estimated motion {est:.1}, true motion {truth:.1}");
    println!("TUD-Stadtmitte as filmed (still camera), IDF1: no compensation {still_none:.1}, estimated motion {still_est:.1}");
    assert!(still_est >= still_none - 0.5, "compensating a still camera costs {:.1} points", still_none - still_est);
    assert!(est > none, "the estimated motion does not help: {est:.1} vs {none:.1}");
    assert!(est >= truth - 1.0, "the estimated motion is more than 1 point below the true one: {est:.1} vs {truth:.1}");
}

/// The unseen sequences are scored with `vibe-edge track --detections <seq>/det/det.txt` and its
/// defaults. A MOTChallenge sequence carries its frames (`<seq>/img1/000001.jpg` …): laid out so,
/// with TUD-Stadtmitte's frames warped along the moving-camera path as JPEG, the default run
/// finds them and compensates, and scores as the library with the estimated motion does; with
/// `--no-compensate` it scores as without.
#[test]
fn a_moving_sequence_laid_out_as_motchallenge_is_compensated_by_default() {
    let Some(Sequence { video, det, gt, frames, path }) =
        sequence("a_moving_sequence_laid_out_as_motchallenge_is_compensated_by_default")
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("TUD-moving");
    for sub in ["img1", "det"] {
        std::fs::create_dir_all(seq.join(sub)).unwrap();
    }
    let mut source = VideoSource::open(&video).unwrap();
    let (mut frame, mut warped) = (Mat::default(), Mat::default());
    let mut written = 0;
    while let Some(info) = source.read_into(&mut frame).unwrap() {
        let f = info.index as u32 + 1;
        if f > frames {
            break;
        }
        warp_to_moving(&path, f, &frame, &mut warped);
        let file = seq.join("img1").join(format!("{f:06}.jpg"));
        let params = opencv::core::Vector::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, 95]);
        assert!(opencv::imgcodecs::imwrite(file.to_str().unwrap(), &warped, &params).unwrap());
        written += 1;
    }
    let (moved_det, moved_gt) = (path.apply_rows(&det), path.apply_rows(&gt));
    vibe_shared::formats::mot::write_mot(&seq.join("det/det.txt"), &moved_det).unwrap();
    std::fs::write(seq.join("seqinfo.ini"), "[Sequence]\nname=TUD-moving\nframeRate=25\n").unwrap();

    // the folder reads as a video of its frames
    let mut folder = VideoSource::open(&seq.join("img1")).unwrap();
    let mut n = 0;
    while folder.read_into(&mut frame).unwrap().is_some() {
        n += 1;
    }
    assert_eq!((n, folder.size()), (written, source.size()), "the frames of the folder");

    let run = |extra: &[&str]| {
        let out = dir.path().join(format!("tracks{}.txt", extra.len()));
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_vibe-edge"))
            .args(["track", "--detections"])
            .arg(seq.join("det/det.txt"))
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(o.status.success(), "{stderr}");
        let hyp = read_mot(&out, MotKind::Tracks).unwrap();
        let c = evaluate(&IouMatcher::MOTCHALLENGE, &boxes(&moved_gt, Some(1.0)), &boxes(&hyp, None)).unwrap();
        (100.0 * Metrics::from_counts(&c).idf1, stderr)
    };
    let (default, said) = run(&[]);
    let (without, said_without) = run(&["--no-compensate"]);
    println!("TUD-Stadtmitte moving, laid out as MOTChallenge (JPEG frames), IDF1: default {default:.1}, --no-compensate {without:.1}");
    assert!(said.contains("camera motion: from the sequence's frames") && said.contains("img1"), "{said}");
    assert!(said.contains("frame rate: 25 Hz"), "{said}");
    assert!(!said_without.contains("camera motion"), "{said_without}");
    assert!(default > without + 2.0, "compensating from the sequence's frames: {default:.1} vs {without:.1}");

    // a folder of frames that are not images named alike is a warning, and the run goes on
    std::fs::write(seq.join("img1").join("copy000002.png"), b"not an image").unwrap();
    let (broken, said) = run(&[]);
    assert!(said.contains("warning: camera motion") && said.contains("named alike"), "{said}");
    assert!((broken - without).abs() < 1e-9, "without compensation: {broken:.1} vs {without:.1}");
}
