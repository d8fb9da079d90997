//! Real-time reading of a live source: a reader thread decodes frames as they arrive and keeps
//! only the newest; the consumer takes the newest when it is ready.
//!
//! Policy when the consumer (the detector) falls behind: drop the oldest — a frame not yet taken
//! is replaced by the next one, and counted in [`LiveReader::dropped`]. The consumer therefore
//! always works on the most recent frame and never on a growing backlog. Three frame buffers
//! circulate by swapping, so the steady state allocates nothing.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

use opencv::core::Mat;

use super::{FrameInfo, FrameSource, SourceError, VideoSource};

struct Slot {
    frame: Mat,
    info: Option<FrameInfo>,
    /// How the reader ended: `Some(Ok)` clean end, `Some(Err)` failure; taken once.
    end: Option<Result<(), SourceError>>,
    closed: bool,
    dropped: u64,
    stop: bool,
}

struct Shared {
    slot: Mutex<Slot>,
    ready: Condvar,
}

fn lock(shared: &Shared) -> MutexGuard<'_, Slot> {
    // A poisoned lock means the other side panicked; the data is still consistent frames.
    shared.slot.lock().unwrap_or_else(|p| p.into_inner())
}

/// A source read on its own thread, newest frame wins.
pub struct LiveReader {
    shared: Arc<Shared>,
    size: (i32, i32),
    fps: f64,
    reader: Option<JoinHandle<()>>,
}

impl LiveReader {
    /// Starts reading `source` on a new thread.
    pub fn start(mut source: VideoSource) -> Self {
        let (size, fps) = (source.size(), source.fps());
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot {
                frame: Mat::default(),
                info: None,
                end: None,
                closed: false,
                dropped: 0,
                stop: false,
            }),
            ready: Condvar::new(),
        });
        let theirs = Arc::clone(&shared);
        let reader = std::thread::spawn(move || {
            let mut buf = Mat::default();
            loop {
                let got = source.read_into(&mut buf);
                let mut s = lock(&theirs);
                if s.stop {
                    return;
                }
                match got {
                    Ok(Some(info)) => {
                        if s.info.is_some() {
                            s.dropped += 1;
                        }
                        std::mem::swap(&mut s.frame, &mut buf);
                        s.info = Some(info);
                    }
                    Ok(None) => s.end = Some(Ok(())),
                    Err(e) => s.end = Some(Err(e)),
                }
                let ended = s.end.is_some();
                drop(s);
                theirs.ready.notify_all();
                if ended {
                    return;
                }
            }
        });
        Self { shared, size, fps, reader: Some(reader) }
    }

    /// Frames replaced before the consumer took them.
    pub fn dropped(&self) -> u64 {
        lock(&self.shared).dropped
    }

    /// Waits for the newest frame not yet taken and swaps it into `frame`; `Ok(None)` once the
    /// source has ended (after its error, if it ended with one, has been returned once).
    pub fn take(&mut self, frame: &mut Mat) -> Result<Option<FrameInfo>, SourceError> {
        let mut s = lock(&self.shared);
        loop {
            if let Some(info) = s.info.take() {
                std::mem::swap(frame, &mut s.frame);
                return Ok(Some(info));
            }
            if s.closed {
                return Ok(None);
            }
            if let Some(end) = s.end.take() {
                s.closed = true;
                return end.map(|()| None);
            }
            s = self.shared.ready.wait(s).unwrap_or_else(|p| p.into_inner());
        }
    }
}

impl Drop for LiveReader {
    fn drop(&mut self) {
        lock(&self.shared).stop = true;
        // Join only a reader that has finished: a live stream's read can block for seconds
        // (reconnect back-off), and the thread ends by itself after its current read.
        if let Some(handle) = self.reader.take() {
            if handle.is_finished() {
                let _ = handle.join();
            }
        }
    }
}

impl FrameSource for LiveReader {
    fn next_frame(&mut self, frame: &mut Mat) -> Result<Option<FrameInfo>, SourceError> {
        self.take(frame)
    }
    fn size(&self) -> (i32, i32) {
        self.size
    }
    fn fps(&self) -> f64 {
        self.fps
    }
    fn declared_frames(&self) -> u64 {
        0
    }
}
