//! Video source: frames from a video file, a network stream (RTSP, HTTP, …) or a V4L2 camera
//! through OpenCV's VideoCapture, each with its 0-based index and its timestamp.
//!
//! Bad input policy: a source that cannot be opened is an error naming it. A file that stops
//! decoding before the frame count its container declares (a truncated or corrupt video) yields
//! every good frame first and then [`SourceError::Truncated`], so the caller keeps what it
//! already processed. A live source (stream or camera) that stops delivering is reopened with
//! back-off ([`Backoff`]); when every attempt fails it ends with [`SourceError::Disconnected`].
//! Nothing here panics on input.

pub mod gmc;
pub mod live;
pub mod pace;

use std::path::{Path, PathBuf};
use std::time::Duration;

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio;

/// Frames fewer than the container's declared count that still count as a clean end: FFmpeg's
/// count for some containers is an estimate from duration × rate and can be one frame high.
pub const FRAME_COUNT_SLACK: u64 = 1;

/// Why a video source failed.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The file is not there.
    #[error("video {path}: file not found")]
    NotFound {
        /// The file asked for.
        path: PathBuf,
    },
    /// OpenCV could not open the source (not a video, a damaged header, no such stream/camera).
    #[error("video {path}: could not be opened as a video ({reason})")]
    Open {
        /// The source asked for.
        path: PathBuf,
        /// Which OpenCV backend tried, and its message if it gave one.
        reason: String,
    },
    /// Decoding stopped before the declared end: the frames before were good and were delivered.
    #[error("video {path}: decoding stopped after frame {good} of {declared} declared (truncated or corrupt file); the {good} good frames were delivered")]
    Truncated {
        /// The file being read.
        path: PathBuf,
        /// How many frames decoded.
        good: u64,
        /// How many frames the container declares.
        declared: u64,
    },
    /// A live source stopped delivering and could not be reopened.
    #[error("video {path}: stream lost after {good} frames; {attempts} reconnection attempts failed")]
    Disconnected {
        /// The source being read.
        path: PathBuf,
        /// Frames delivered in all.
        good: u64,
        /// Reopen attempts made after the last loss.
        attempts: u32,
    },
    /// OpenCV raised an error while reading a frame.
    #[error("video {path}: error reading frame {index}: {reason}")]
    Read {
        /// The source being read.
        path: PathBuf,
        /// 0-based index of the frame that failed.
        index: u64,
        /// OpenCV's message.
        reason: String,
    },
}

/// Where frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceSpec {
    /// A video file (anything OpenCV's FFmpeg backend opens), or a folder of numbered images.
    File(PathBuf),
    /// A network stream URL (`rtsp://`, `rtsps://`, `http://`, `https://`, `udp://`, `tcp://`).
    Stream(String),
    /// A V4L2 camera by index (`/dev/video<N>`).
    Camera(i32),
}

impl SourceSpec {
    /// Reads a command-line source: a URL with a stream scheme, `/dev/video<N>`, else a file.
    pub fn parse(s: &str) -> Self {
        const SCHEMES: [&str; 6] = ["rtsp://", "rtsps://", "http://", "https://", "udp://", "tcp://"];
        if SCHEMES.iter().any(|p| s.to_ascii_lowercase().starts_with(p)) {
            return Self::Stream(s.to_string());
        }
        if let Some(n) = s.strip_prefix("/dev/video").and_then(|n| n.parse().ok()) {
            return Self::Camera(n);
        }
        Self::File(PathBuf::from(s))
    }

    /// How the source is named in messages.
    pub fn name(&self) -> PathBuf {
        match self {
            Self::File(p) => p.clone(),
            Self::Stream(url) => PathBuf::from(url),
            Self::Camera(n) => PathBuf::from(format!("/dev/video{n}")),
        }
    }

    /// Whether frames keep coming until the source is closed (a stream or a camera).
    pub fn is_live(&self) -> bool {
        !matches!(self, Self::File(_))
    }
}

/// How a lost live source is reopened: waits of `first`, doubling up to `max`, `attempts`
/// times; the count restarts once a frame is delivered again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    /// Wait before the first reopen attempt.
    pub first: Duration,
    /// Longest wait between attempts.
    pub max: Duration,
    /// Attempts before giving up.
    pub attempts: u32,
}

impl Default for Backoff {
    /// 0.5 s, 1 s, 2 s, 4 s, 8 s: about 15 s of trying, longer than a camera's typical reboot
    /// of its streaming service, short enough that a dead camera is reported within a minute.
    fn default() -> Self {
        Self { first: Duration::from_millis(500), max: Duration::from_secs(8), attempts: 5 }
    }
}

impl Backoff {
    /// The wait before attempt `n` (0-based).
    pub fn delay(&self, n: u32) -> Duration {
        let factor = 1u32.checked_shl(n.min(31)).unwrap_or(u32::MAX);
        self.first.saturating_mul(factor).min(self.max)
    }
}

/// What the source knows about one delivered frame (the pixels are in the caller's `Mat`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameInfo {
    /// 0-based index of the frame delivered (MOTChallenge frame = index + 1).
    pub index: u64,
    /// Presentation time in milliseconds from the start (for a reopened stream: continues from
    /// the frames before the loss).
    pub timestamp_ms: f64,
}

/// A video source opened for sequential reading.
pub struct VideoSource {
    spec: SourceSpec,
    path: PathBuf,
    capture: videoio::VideoCapture,
    fps: f64,
    declared_frames: u64,
    width: i32,
    height: i32,
    next_index: u64,
    finished: bool,
    backoff: Backoff,
    reconnects: u32,
    /// Timestamp offset added after a reopen, so timestamps keep increasing.
    offset_ms: f64,
    last_ms: f64,
}

fn open_capture(spec: &SourceSpec, path: &Path) -> Result<videoio::VideoCapture, SourceError> {
    let open_err = |reason: String| SourceError::Open { path: path.to_path_buf(), reason };
    let (capture, backend) = match spec {
        SourceSpec::File(p) if p.is_dir() => {
            let first = first_image(p).map_err(open_err)?;
            let name = first.to_str().ok_or_else(|| open_err("the path is not valid UTF-8".into()))?;
            // OpenCV reads the number in the first file's name as the sequence's start and its
            // digits as the pattern (`000001.jpg` → `%06d.jpg` from 1)
            (videoio::VideoCapture::from_file(name, videoio::CAP_IMAGES), "OpenCV image-sequence backend")
        }
        SourceSpec::File(p) => {
            let name = p.to_str().ok_or_else(|| open_err("the path is not valid UTF-8".into()))?;
            (videoio::VideoCapture::from_file(name, videoio::CAP_FFMPEG), "OpenCV FFmpeg backend")
        }
        SourceSpec::Stream(url) => {
            (videoio::VideoCapture::from_file(url, videoio::CAP_FFMPEG), "OpenCV FFmpeg backend")
        }
        SourceSpec::Camera(n) => (videoio::VideoCapture::new(*n, videoio::CAP_V4L2), "OpenCV V4L2 backend"),
    };
    let capture = capture.map_err(|e| open_err(format!("{backend}: {}", e.message)))?;
    if !capture.is_opened().unwrap_or(false) {
        return Err(open_err(backend.into()));
    }
    Ok(capture)
}

/// Image files a folder of frames may hold (lower case).
const IMAGE_EXTENSIONS: [&str; 4] = ["jpg", "jpeg", "png", "bmp"];

/// The first frame of a folder of numbered images (`img1/000001.jpg`, MOTChallenge's layout):
/// the image file whose name ends in the lowest number, all of them named alike.
fn first_image(dir: &Path) -> Result<PathBuf, String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("cannot read the folder: {e}"))?;
    // (path, name before the number, digits, extension), in name order
    let mut frames: Vec<(PathBuf, String, usize, String)> = entries
        .flatten()
        .filter_map(|entry| {
            let path = entry.path();
            let stem = path.file_stem()?.to_str()?.to_string();
            let ext = path.extension()?.to_str()?.to_string();
            if !IMAGE_EXTENSIONS.contains(&ext.to_ascii_lowercase().as_str()) {
                return None;
            }
            let digits = stem.len() - stem.trim_end_matches(|c: char| c.is_ascii_digit()).len();
            (digits > 0).then(|| (path, stem[..stem.len() - digits].to_string(), digits, ext))
        })
        .collect();
    frames.sort();
    let first =
        frames.first().ok_or_else(|| format!("no numbered images ({}) in the folder", IMAGE_EXTENSIONS.join(", ")))?;
    if let Some(odd) = frames.iter().find(|f| (&f.1, f.2, &f.3) != (&first.1, first.2, &first.3)) {
        return Err(format!(
            "a folder of frames holds images named alike (e.g. 000001.jpg, 000002.jpg); {} does not match {}{}.{}",
            odd.0.display(),
            first.1,
            "N".repeat(first.2),
            first.3
        ));
    }
    // named alike (one prefix, one width of digits), the first name is the lowest number
    Ok(first.0.clone())
}

impl VideoSource {
    /// Opens a video file through OpenCV's FFmpeg backend, or a folder of numbered images
    /// (`img1/000001.jpg` …, MOTChallenge's layout) through its image-sequence backend.
    pub fn open(path: &Path) -> Result<Self, SourceError> {
        Self::open_spec(&SourceSpec::File(path.to_path_buf()))
    }

    /// Opens any source: a file, a stream URL or a V4L2 camera.
    pub fn open_spec(spec: &SourceSpec) -> Result<Self, SourceError> {
        let path = spec.name();
        if let SourceSpec::File(p) = spec {
            if !p.is_file() && !p.is_dir() {
                return Err(SourceError::NotFound { path });
            }
        }
        let capture = open_capture(spec, &path)?;
        let prop = |p: i32| capture.get(p).unwrap_or(0.0);
        let fps = prop(videoio::CAP_PROP_FPS);
        let count = prop(videoio::CAP_PROP_FRAME_COUNT);
        let (width, height) = (prop(videoio::CAP_PROP_FRAME_WIDTH) as i32, prop(videoio::CAP_PROP_FRAME_HEIGHT) as i32);
        if width <= 0 || height <= 0 {
            return Err(SourceError::Open { path, reason: "no video stream with a frame size".into() });
        }
        Ok(Self {
            spec: spec.clone(),
            path,
            capture,
            fps: if fps.is_finite() && fps > 0.0 { fps } else { 0.0 },
            declared_frames: if !spec.is_live() && count.is_finite() && count > 0.0 { count as u64 } else { 0 },
            width,
            height,
            next_index: 0,
            finished: false,
            backoff: Backoff::default(),
            reconnects: 0,
            offset_ms: 0.0,
            last_ms: 0.0,
        })
    }

    /// Replaces the reconnection policy of a live source (files are never reopened).
    pub fn set_backoff(&mut self, backoff: Backoff) {
        self.backoff = backoff;
    }

    /// Times a live source was reopened after a loss.
    pub fn reconnects(&self) -> u32 {
        self.reconnects
    }

    /// The name of this source (file path, URL or device) as used in messages.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Frames per second the source declares (0 when it declares none).
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// Number of frames the file declares (0 when unknown, and for live sources).
    pub fn declared_frames(&self) -> u64 {
        self.declared_frames
    }

    /// Frame size in pixels (width, height).
    pub fn size(&self) -> (i32, i32) {
        (self.width, self.height)
    }

    /// One decode: `Ok(true)` with a frame in `frame`, `Ok(false)` when none came.
    fn grab(&mut self, frame: &mut Mat) -> Result<bool, SourceError> {
        let index = self.next_index;
        let got = self.capture.read(frame).map_err(|e| SourceError::Read {
            path: self.path.clone(),
            index,
            reason: e.message.clone(),
        })?;
        Ok(got && !frame.empty())
    }

    /// Reopens a lost live source with back-off and reads its first frame into `frame`.
    fn reconnect(&mut self, frame: &mut Mat) -> Result<(), SourceError> {
        for attempt in 0..self.backoff.attempts {
            std::thread::sleep(self.backoff.delay(attempt));
            let Ok(capture) = open_capture(&self.spec, &self.path) else { continue };
            self.capture = capture;
            if matches!(self.grab(frame), Ok(true)) {
                self.reconnects += 1;
                // Continue the clock one frame period after the last delivered frame.
                let period = if self.fps > 0.0 { 1000.0 / self.fps } else { 0.0 };
                let raw = self.capture.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(0.0);
                self.offset_ms = self.last_ms + period - if raw.is_finite() { raw } else { 0.0 };
                return Ok(());
            }
        }
        Err(SourceError::Disconnected {
            path: self.path.clone(),
            good: self.next_index,
            attempts: self.backoff.attempts,
        })
    }

    /// Decodes the next frame into `frame` (its buffer is reused when the size matches).
    /// `Ok(None)` at a clean end; [`SourceError::Truncated`] once, at an early end of a file;
    /// [`SourceError::Disconnected`] once, when a live source cannot be reopened.
    pub fn read_into(&mut self, frame: &mut Mat) -> Result<Option<FrameInfo>, SourceError> {
        if self.finished {
            return Ok(None);
        }
        let index = self.next_index;
        let got = match self.grab(frame) {
            Ok(got) => got,
            Err(_) if self.spec.is_live() => false, // a live source's read error is a loss
            Err(e) => {
                self.finished = true;
                return Err(e);
            }
        };
        if !got {
            if self.spec.is_live() {
                if let Err(e) = self.reconnect(frame) {
                    self.finished = true;
                    return Err(e);
                }
            } else {
                self.finished = true;
                if self.declared_frames > 0 && index + FRAME_COUNT_SLACK < self.declared_frames {
                    return Err(SourceError::Truncated {
                        path: self.path.clone(),
                        good: index,
                        declared: self.declared_frames,
                    });
                }
                return Ok(None);
            }
        }
        self.next_index += 1;
        let pos = self.capture.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(f64::NAN);
        let timestamp_ms = if pos.is_finite() && (pos > 0.0 || index == 0) {
            pos + self.offset_ms
        } else if self.fps > 0.0 {
            index as f64 * 1000.0 / self.fps
        } else {
            0.0
        };
        self.last_ms = timestamp_ms;
        Ok(Some(FrameInfo { index, timestamp_ms }))
    }
}

/// Anything that delivers frames one after the other (a [`VideoSource`], a [`live::LiveReader`]).
pub trait FrameSource {
    /// The next frame into `frame`; `Ok(None)` at the end.
    fn next_frame(&mut self, frame: &mut Mat) -> Result<Option<FrameInfo>, SourceError>;
    /// Frame size in pixels (width, height).
    fn size(&self) -> (i32, i32);
    /// Declared frames per second (0 when unknown).
    fn fps(&self) -> f64;
    /// Declared number of frames (0 when unknown or live).
    fn declared_frames(&self) -> u64;
}

impl FrameSource for VideoSource {
    fn next_frame(&mut self, frame: &mut Mat) -> Result<Option<FrameInfo>, SourceError> {
        self.read_into(frame)
    }
    fn size(&self) -> (i32, i32) {
        VideoSource::size(self)
    }
    fn fps(&self) -> f64 {
        VideoSource::fps(self)
    }
    fn declared_frames(&self) -> u64 {
        VideoSource::declared_frames(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_are_read_from_the_command_line_form() {
        assert_eq!(SourceSpec::parse("rtsp://cam/stream"), SourceSpec::Stream("rtsp://cam/stream".into()));
        assert_eq!(SourceSpec::parse("HTTP://x/v.avi"), SourceSpec::Stream("HTTP://x/v.avi".into()));
        assert_eq!(SourceSpec::parse("/dev/video2"), SourceSpec::Camera(2));
        assert_eq!(SourceSpec::parse("/dev/videox"), SourceSpec::File("/dev/videox".into()));
        assert_eq!(SourceSpec::parse("a/b.mp4"), SourceSpec::File("a/b.mp4".into()));
        assert!(SourceSpec::Camera(0).is_live() && !SourceSpec::File("f".into()).is_live());
    }

    #[test]
    fn backoff_doubles_up_to_its_cap() {
        let b = Backoff::default();
        let waits: Vec<u64> = (0..6).map(|n| b.delay(n).as_millis() as u64).collect();
        assert_eq!(waits, vec![500, 1000, 2000, 4000, 8000, 8000]);
        assert_eq!(b.delay(u32::MAX), b.max);
    }

    #[test]
    fn a_folder_of_frames_starts_at_its_lowest_number_and_is_named_alike() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["000003.jpg", "000001.jpg", "000002.jpg", "README.txt", "thumbs.db"] {
            std::fs::write(dir.path().join(name), b"").unwrap();
        }
        assert_eq!(first_image(dir.path()).unwrap(), dir.path().join("000001.jpg"));
        std::fs::write(dir.path().join("frame0007.png"), b"").unwrap();
        let e = first_image(dir.path()).unwrap_err();
        assert!(e.contains("named alike") && e.contains("NNNNNN.jpg"), "{e}");
        let empty = tempfile::tempdir().unwrap();
        assert!(first_image(empty.path()).unwrap_err().contains("no numbered images"));
        let e = VideoSource::open(empty.path()).err().unwrap().to_string();
        assert!(e.contains(&empty.path().display().to_string()) && e.contains("no numbered images"), "{e}");
    }
}
