//! OpenCV (Debian's 4.6 through the `opencv` crate): a video is written and read back with its
//! pixel values, a real H.264 file decodes through FFmpeg, and `findHomography` recovers a known
//! homography.

use opencv::core::{self, Mat, Point2f, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{calib3d, videoio};

const FRAMES: i32 = 12;
const W: i32 = 64;
const H: i32 = 48;

/// Frame i is a flat colour (B, G, R) = (20 + 15 i, 200 − 10 i, 90): MJPEG keeps flat colours
/// to within a few levels.
fn frame_colour(i: i32) -> [f64; 3] {
    [20.0 + 15.0 * i as f64, 200.0 - 10.0 * i as f64, 90.0]
}

#[test]
fn video_round_trip_keeps_frames_and_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("round_trip.avi");
    let path_str = path.to_str().unwrap();

    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut writer = videoio::VideoWriter::new(path_str, fourcc, 15.0, Size::new(W, H), true).unwrap();
    assert!(writer.is_opened().unwrap(), "VideoWriter did not open {path_str}");
    for i in 0..FRAMES {
        let [b, g, r] = frame_colour(i);
        let frame = Mat::new_rows_cols_with_default(H, W, core::CV_8UC3, Scalar::new(b, g, r, 0.0)).unwrap();
        writer.write(&frame).unwrap();
    }
    writer.release().unwrap();

    let mut cap = videoio::VideoCapture::from_file(path_str, videoio::CAP_FFMPEG).unwrap();
    assert!(cap.is_opened().unwrap(), "FFmpeg backend could not open {path_str}");
    let mut frame = Mat::default();
    let mut n = 0;
    while cap.read(&mut frame).unwrap() && !frame.empty() {
        assert_eq!((frame.cols(), frame.rows()), (W, H));
        let mean = core::mean(&frame, &core::no_array()).unwrap();
        let want = frame_colour(n);
        for c in 0..3 {
            assert!((mean[c] - want[c]).abs() < 4.0, "frame {n} channel {c}: mean {} want {}", mean[c], want[c]);
        }
        n += 1;
    }
    assert_eq!(n, FRAMES, "frames read back");
}

#[test]
fn real_h264_video_decodes() {
    let Some(video) =
        vibe_shared::testdata::require("data/video/traffic_overhead_640x360.mp4", "real_h264_video_decodes")
    else {
        return;
    };
    let mut cap = videoio::VideoCapture::from_file(video.to_str().unwrap(), videoio::CAP_FFMPEG).unwrap();
    assert!(cap.is_opened().unwrap());
    assert_eq!(cap.get(videoio::CAP_PROP_FRAME_WIDTH).unwrap(), 640.0);
    assert_eq!(cap.get(videoio::CAP_PROP_FRAME_HEIGHT).unwrap(), 360.0);
    let mut frame = Mat::default();
    let mut n = 0;
    while n < 10 && cap.read(&mut frame).unwrap() {
        assert_eq!((frame.cols(), frame.rows(), frame.channels()), (640, 360, 3));
        n += 1;
    }
    assert_eq!(n, 10);
    // A real street frame is not flat.
    let mut mean = Mat::default();
    let mut stddev = Mat::default();
    core::mean_std_dev(&frame, &mut mean, &mut stddev, &core::no_array()).unwrap();
    assert!(*stddev.at::<f64>(0).unwrap() > 10.0);
}

#[test]
fn find_homography_recovers_a_known_mapping() {
    // A plane-to-image homography with perspective, normalised so H[2][2] = 1.
    let h_true = [[1.2, 0.1, 30.0], [-0.05, 0.9, 12.0], [0.0008, 0.0005, 1.0]];
    let apply = |x: f64, y: f64| {
        let w = h_true[2][0] * x + h_true[2][1] * y + h_true[2][2];
        (
            (h_true[0][0] * x + h_true[0][1] * y + h_true[0][2]) / w,
            (h_true[1][0] * x + h_true[1][1] * y + h_true[1][2]) / w,
        )
    };
    let mut src = Vector::<Point2f>::new();
    let mut dst = Vector::<Point2f>::new();
    for (x, y) in
        [(0.0, 0.0), (100.0, 0.0), (100.0, 80.0), (0.0, 80.0), (50.0, 40.0), (20.0, 70.0), (80.0, 10.0), (60.0, 60.0)]
    {
        let (u, v) = apply(x, y);
        src.push(Point2f::new(x as f32, y as f32));
        dst.push(Point2f::new(u as f32, v as f32));
    }
    let mut mask = Mat::default();
    let h = calib3d::find_homography(&src, &dst, &mut mask, 0, 3.0).unwrap();
    assert_eq!((h.rows(), h.cols()), (3, 3));
    let s = *h.at_2d::<f64>(2, 2).unwrap();
    for r in 0..3 {
        for c in 0..3 {
            let got = *h.at_2d::<f64>(r, c).unwrap() / s;
            let want = h_true[r as usize][c as usize];
            assert!((got - want).abs() < 1e-4 * want.abs() + 1e-7, "H[{r}][{c}] = {got}, want {want}");
        }
    }
}
