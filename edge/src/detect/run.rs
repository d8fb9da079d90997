//! Detection over a whole video: source → detector → MOTChallenge rows (and an optional
//! overlay video), with per-stage times. Used by `vibe-edge detect` and by the tests.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use opencv::core::{Mat, Size};
use opencv::prelude::*;
use opencv::videoio;

use vibe_shared::formats::mot::MotRow;
use vibe_shared::Detection;

use super::{overlay, Detector, StageTimes};
use crate::source::pace::RatePacer;
use crate::source::{FrameSource, SourceError};

/// Frame rate written into an overlay video when the source declares none.
pub const OVERLAY_FALLBACK_FPS: f64 = 15.0;

/// How to run detection over a video.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VideoOptions {
    /// Detect on every N-th frame (0 and 1 both mean every frame), starting with frame 0.
    pub every: u64,
    /// Detect at this rate from the frames' timestamps instead ([`RatePacer`]'s policy);
    /// takes the place of `every` when set.
    pub rate_hz: Option<f64>,
    /// Write the detected frames with their boxes drawn to this video (MPEG-4 Part 2).
    pub overlay: Option<PathBuf>,
    /// Stop after this many frames have been read (`None`: the whole video).
    pub max_frames: Option<u64>,
    /// Resize every decoded frame to (width, height) before detection — to measure a larger
    /// camera with a smaller clip (timed with decoding); `None` keeps the source size.
    pub resize: Option<(i32, i32)>,
}

/// What a run over a video produced.
#[derive(Debug)]
pub struct VideoReport {
    /// Detections as MOTChallenge rows (frame = video frame + 1, id −1, class code in column 8).
    pub rows: Vec<MotRow>,
    /// Frames decoded from the video.
    pub frames_read: u64,
    /// Frames the detector ran on.
    pub frames_detected: u64,
    /// Time spent decoding frames (all frames read).
    pub decode: Duration,
    /// Detector stage times (frames detected only).
    pub stages: StageTimes,
    /// Set when the video ended early (truncated or corrupt); every row before it is kept.
    pub stopped: Option<SourceError>,
}

/// Runs `detector` over `source`; `progress(frames_read, declared_frames)` is called per frame.
pub fn detect_video(
    source: &mut impl FrameSource,
    detector: &mut Detector,
    options: &VideoOptions,
    mut progress: impl FnMut(u64, u64),
) -> anyhow::Result<VideoReport> {
    let every = options.every.max(1);
    let mut pacer = match options.rate_hz {
        Some(hz) => Some(RatePacer::new(hz).ok_or_else(|| anyhow::anyhow!("rate {hz} Hz is not a positive number"))?),
        None => None,
    };
    let size = options.resize.unwrap_or_else(|| source.size());
    if size.0 <= 0 || size.1 <= 0 {
        anyhow::bail!("frame size {}x{} is not positive", size.0, size.1);
    }
    let mut writer = match &options.overlay {
        Some(path) => Some(open_overlay(path, source, size)?),
        None => None,
    };
    let mut report = VideoReport {
        rows: Vec::new(),
        frames_read: 0,
        frames_detected: 0,
        decode: Duration::ZERO,
        stages: StageTimes::default(),
        stopped: None,
    };
    let mut frame = Mat::default();
    let mut decoded = Mat::default();
    loop {
        if options.max_frames.is_some_and(|m| report.frames_read >= m) {
            break;
        }
        let t0 = Instant::now();
        let target = if options.resize.is_some() { &mut decoded } else { &mut frame };
        let info = match source.next_frame(target) {
            Ok(Some(info)) => info,
            Ok(None) => break,
            Err(e) => {
                report.stopped = Some(e);
                break;
            }
        };
        if options.resize.is_some() {
            let to = opencv::core::Size::new(size.0, size.1);
            opencv::imgproc::resize(&decoded, &mut frame, to, 0.0, 0.0, opencv::imgproc::INTER_LINEAR)?;
        }
        report.decode += t0.elapsed();
        report.frames_read += 1;
        progress(report.frames_read, source.declared_frames());
        let due = match pacer.as_mut() {
            Some(p) => p.admit(info.timestamp_ms),
            None => info.index % every == 0,
        };
        if !due {
            continue;
        }
        let boxes = detector.detect_timed(&frame, &mut report.stages)?;
        report.frames_detected += 1;
        let mot_frame = u32::try_from(info.index + 1).unwrap_or(u32::MAX);
        report.rows.extend(boxes.iter().map(|b| {
            MotRow::from_detection(&Detection {
                frame: mot_frame,
                bbox: b.bbox,
                score: f64::from(b.score),
                class: Some(b.class),
                ground: None,
            })
        }));
        if let Some((w, path)) = writer.as_mut() {
            overlay::draw(&mut frame, boxes)
                .and_then(|()| w.write(&frame))
                .map_err(|e| anyhow::anyhow!("overlay video {}: {}", path.display(), e.message))?;
        }
    }
    if let Some((mut w, path)) = writer {
        w.release().map_err(|e| anyhow::anyhow!("overlay video {}: {}", path.display(), e.message))?;
    }
    Ok(report)
}

fn open_overlay(
    path: &std::path::Path,
    source: &impl FrameSource,
    (w, h): (i32, i32),
) -> anyhow::Result<(videoio::VideoWriter, PathBuf)> {
    let fail = |why: String| anyhow::anyhow!("overlay video {}: could not be opened for writing{why}", path.display());
    let name = path.to_str().ok_or_else(|| fail(": the path is not valid UTF-8".into()))?;
    let fourcc = videoio::VideoWriter::fourcc('m', 'p', '4', 'v').map_err(|e| fail(format!(": {}", e.message)))?;
    let fps = if source.fps() > 0.0 { source.fps() } else { OVERLAY_FALLBACK_FPS };
    let writer = videoio::VideoWriter::new_with_backend(name, videoio::CAP_FFMPEG, fourcc, fps, Size::new(w, h), true)
        .map_err(|e| fail(format!(": {}", e.message)))?;
    if !writer.is_opened().unwrap_or(false) {
        return Err(fail(String::new()));
    }
    Ok((writer, path.to_path_buf()))
}
