//! The video source on real files: every frame with its index and timestamp, and a truncated
//! copy that yields its good frames and then one clear error, never a panic.

use std::path::{Path, PathBuf};

use opencv::core::Mat;
use opencv::prelude::*;
use vibe_edge::source::{SourceError, VideoSource};

/// Reads a source to its end: the frames' (index, timestamp) and how it ended.
fn drain(path: &Path) -> (Vec<(u64, f64)>, Option<SourceError>) {
    let mut source = VideoSource::open(path).unwrap();
    let mut frame = Mat::default();
    let mut seen = Vec::new();
    loop {
        match source.read_into(&mut frame) {
            Ok(Some(info)) => {
                assert_eq!((frame.cols(), frame.rows()), source.size());
                seen.push((info.index, info.timestamp_ms));
            }
            Ok(None) => return (seen, None),
            Err(e) => {
                // After the error the source stays ended.
                assert!(matches!(source.read_into(&mut frame), Ok(None)));
                return (seen, Some(e));
            }
        }
    }
}

/// A copy of the first `bytes` bytes of `src` in `dir`.
fn truncated_copy(src: &Path, dir: &Path, bytes: usize) -> PathBuf {
    let data = std::fs::read(src).unwrap();
    let out = dir.join(format!("truncated_{}", src.file_name().unwrap().to_string_lossy()));
    std::fs::write(&out, &data[..bytes.min(data.len())]).unwrap();
    out
}

#[test]
fn a_whole_video_gives_every_frame_with_its_timestamp() {
    let Some(video) = vibe_shared::testdata::require("data/video/vtest.avi", "a_whole_video_gives_every_frame") else {
        return;
    };
    let source = VideoSource::open(&video).unwrap();
    assert_eq!((source.size(), source.declared_frames()), ((768, 576), 795));
    let fps = source.fps();
    assert!(fps > 0.0);
    let (frames, end) = drain(&video);
    assert!(end.is_none(), "{end:?}");
    assert_eq!(frames.len(), 795);
    for (n, &(index, ms)) in frames.iter().enumerate() {
        assert_eq!(index, n as u64);
        assert!((ms - n as f64 * 1000.0 / fps).abs() < 1.0, "frame {n}: {ms} ms at {fps} fps");
    }
}

#[test]
fn a_truncated_video_gives_its_good_frames_then_one_clear_error() {
    let Some(video) = vibe_shared::testdata::require("data/video/vtest.avi", "a_truncated_video_gives_its_good_frames")
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // 3 MB of the 8.1 MB AVI: its header (795 frames declared) and about a third of the frames.
    let cut = truncated_copy(&video, dir.path(), 3_000_000);
    let (frames, end) = drain(&cut);
    assert!(frames.len() > 200 && frames.len() < 795, "{} frames", frames.len());
    match end {
        Some(SourceError::Truncated { path, good, declared }) => {
            assert_eq!((path, good, declared), (cut.clone(), frames.len() as u64, 795));
        }
        other => panic!("expected a truncation error, got {other:?}"),
    }
    let err = SourceError::Truncated { path: cut.clone(), good: 287, declared: 795 }.to_string();
    assert!(err.starts_with(&format!("video {}: decoding stopped after frame 287 of 795", cut.display())), "{err}");
}

#[test]
fn a_truncated_mp4_without_its_index_is_an_open_error_naming_the_file() {
    let Some(video) =
        vibe_shared::testdata::require("data/video/traffic_overhead_640x360.mp4", "a_truncated_mp4_is_an_open_error")
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let cut = truncated_copy(&video, dir.path(), 300_000);
    let err = VideoSource::open(&cut).err().expect("a truncated MP4 without its moov atom does not open");
    assert!(matches!(err, SourceError::Open { .. }), "{err:?}");
    assert!(err.to_string().contains(&cut.display().to_string()), "{err}");
}

#[test]
fn missing_and_non_video_files_are_errors_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.mp4");
    let err = VideoSource::open(&missing).err().unwrap();
    assert_eq!(err.to_string(), format!("video {}: file not found", missing.display()));
    let text = dir.path().join("text.avi");
    std::fs::write(&text, "this is not a video\n").unwrap();
    let err = VideoSource::open(&text).err().unwrap();
    assert!(err.to_string().starts_with(&format!("video {}: could not be opened", text.display())), "{err}");
}

/// Serves `pieces` HTTP connections, each with the first `cut` bytes of `data` under a
/// Content-Length of the whole file (the connection drops mid-body), then stops listening.
fn flaky_http_server(data: Vec<u8>, cut: usize, pieces: usize) -> String {
    use std::io::{Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/vtest.avi", listener.local_addr().unwrap());
    std::thread::spawn(move || {
        for _ in 0..pieces {
            let Ok((mut conn, _)) = listener.accept() else { return };
            let mut request = Vec::new();
            let mut buf = [0u8; 1024];
            while !request.windows(4).any(|w| w == b"\r\n\r\n") {
                match conn.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => request.extend_from_slice(&buf[..n]),
                }
            }
            let head = format!(
                "HTTP/1.1 200 OK\r\nContent-Type: video/x-msvideo\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                data.len()
            );
            let _ = conn.write_all(head.as_bytes()).and_then(|()| conn.write_all(&data[..cut]));
        }
    });
    url
}

#[test]
fn a_dropped_stream_is_reopened_then_reported_lost() {
    let Some(video) = vibe_shared::testdata::require("data/video/vtest.avi", "a_dropped_stream_is_reopened") else {
        return;
    };
    let url = flaky_http_server(std::fs::read(&video).unwrap(), 2_000_000, 2);
    let spec = vibe_edge::source::SourceSpec::parse(&url);
    let mut source = VideoSource::open_spec(&spec).unwrap();
    let fast = vibe_edge::source::Backoff {
        first: std::time::Duration::from_millis(10),
        max: std::time::Duration::from_millis(40),
        attempts: 3,
    };
    source.set_backoff(fast);
    let mut frame = Mat::default();
    let mut stamps = Vec::new();
    let end = loop {
        match source.read_into(&mut frame) {
            Ok(Some(info)) => {
                assert_eq!(info.index, stamps.len() as u64);
                stamps.push(info.timestamp_ms);
            }
            Ok(None) => break None,
            Err(e) => break Some(e),
        }
    };
    // Two pieces of ~190 frames each, joined by one reconnection; then the server is gone.
    assert_eq!(source.reconnects(), 1);
    assert!(stamps.len() > 300 && stamps.len() < 795, "{} frames", stamps.len());
    assert!(stamps.windows(2).all(|w| w[1] > w[0]), "timestamps keep increasing across the reopen");
    match end {
        Some(SourceError::Disconnected { path, good, attempts }) => {
            assert_eq!((path, good, attempts), (PathBuf::from(&url), stamps.len() as u64, 3));
        }
        other => panic!("expected a lost stream, got {other:?}"),
    }
    assert!(matches!(source.read_into(&mut frame), Ok(None)));
}

#[test]
fn a_missing_camera_is_an_open_error_naming_the_device() {
    let spec = vibe_edge::source::SourceSpec::parse("/dev/video97");
    let err = VideoSource::open_spec(&spec).err().expect("no /dev/video97 here");
    assert!(err.to_string().starts_with("video /dev/video97: could not be opened as a video (OpenCV V4L2"), "{err}");
}

#[test]
fn a_slow_consumer_of_a_live_reader_gets_the_newest_frames_and_drops_are_counted() {
    let Some(video) = vibe_shared::testdata::require("data/video/vtest.avi", "a_slow_consumer_of_a_live_reader") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let cut = truncated_copy(&video, dir.path(), 3_000_000); // 287 good frames, then an error
    let mut live = vibe_edge::source::live::LiveReader::start(VideoSource::open(&cut).unwrap());
    let mut frame = Mat::default();
    let mut taken = Vec::new();
    let end = loop {
        match live.take(&mut frame) {
            Ok(Some(info)) => {
                assert_eq!((frame.cols(), frame.rows()), (768, 576));
                taken.push(info.index);
                std::thread::sleep(std::time::Duration::from_millis(4)); // a detector slower than decoding
            }
            Ok(None) => break None,
            Err(e) => break Some(e),
        }
    };
    assert!(matches!(end, Some(SourceError::Truncated { good: 287, .. })), "{end:?}");
    assert!(matches!(live.take(&mut frame), Ok(None)));
    assert!(taken.windows(2).all(|w| w[1] > w[0]), "frames come in order");
    assert_eq!(taken.len() as u64 + live.dropped(), 287, "every frame is either taken or counted as dropped");
    assert!(live.dropped() > 0 && taken.len() > 10, "{} taken, {} dropped", taken.len(), live.dropped());
    assert_eq!(taken.last(), Some(&286), "the newest frame is never dropped");
}
