//! Multi-object tracking: the ViBe tracker (the paper's appendix) and two baselines beside it.
//!
//! - [`vibe`]: the ViBe tracker — a Kalman filter per track, stage 1 appearance (when the
//!   detections carry features), stage 2 IOU, stage 3 nearest neighbour, a
//!   tentative → confirmed → lost → deleted lifecycle, classes apart. It runs in image space or
//!   on the ground plane through one [`vibe::Projector`].
//! - [`sort`]: SORT, as `abewley/sort` runs it (image space, IOU + Hungarian).
//! - [`iou`]: the IOU tracker of Bochinski et al. (greedy IOU, no motion model).
//! - [`kalman`], [`boxes`], [`assign`]: the constant-velocity filter, the box conversions and the
//!   assignment (Hungarian, greedy) that the trackers share.
//! - [`run`]: feeding a whole MOTChallenge detection file through a tracker, and offline
//!   interpolation across short gaps.
//!
//! After warm-up none of the trackers allocates per frame: every buffer is sized once from the
//! configured capacity (and grows only if a frame exceeds it).

pub mod assign;
pub mod boxes;
pub mod iou;
pub mod kalman;
pub mod run;
pub mod sort;
pub mod vibe;

use vibe_shared::{Detection, Track};

pub use iou::{IouConfig, IouTracker};
pub use sort::{SortConfig, SortTracker};
pub use vibe::{ImageSpace, Projector, ViBeConfig, ViBeTracker};

/// A tracker fed one frame at a time.
pub trait FrameTracker {
    /// Track one frame's detections (frames in increasing order, every frame, even an empty one).
    /// Returns the rows this call reports: the confirmed tracks of this frame and, for a track
    /// confirmed in this frame, the rows it had before (with their earlier `frame`).
    fn update(&mut self, frame: u32, detections: &[Detection]) -> &[Track];
}

/// How many rows a track remembers before it is confirmed.
pub const HISTORY: usize = 32;

/// A track's rows from before its confirmation, kept in place (no heap).
pub type History = heapless::Vec<Track, HISTORY>;

/// Keep `row`, dropping the oldest when the history is full.
fn remember(history: &mut History, row: Track) {
    if history.is_full() {
        history.remove(0);
    }
    // cannot fail: there is room now
    let _ = history.push(row);
}
