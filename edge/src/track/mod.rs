//! Multi-object tracking: the ViBe tracker (the paper's appendix) and two baselines beside it.
//!
//! - [`vibe`]: the ViBe tracker — a Kalman filter per track, stage 1 appearance (when the
//!   detections carry features), stage 2 IOU, stage 3 nearest neighbour, a
//!   tentative → confirmed → lost → deleted lifecycle, classes apart. It runs in image space or
//!   on the ground plane through one [`vibe::Projector`].
//! - [`sort`]: SORT, as `abewley/sort` runs it (image space, IOU + Hungarian).
//! - [`bytetrack`]: ByteTrack, as its repository runs it on MOT17 (image space, BYTE's second
//!   association with low-score detections).
//! - [`ocsort`]: OC-SORT, as its repository runs it (SORT plus observation-centric re-update,
//!   momentum and recovery).
//! - [`iou`]: the IOU tracker of Bochinski et al. (greedy IOU, no motion model).
//! - [`kalman`], [`boxes`], [`assign`]: the constant-velocity filter, the box conversions and the
//!   assignment (Hungarian, greedy) that the trackers share.
//! - [`cmc`]: camera-motion compensation ([`cmc::ImageMotion`], fed to
//!   [`FrameTracker::compensate`] before a frame's update).
//! - [`variants`]: moving-camera and lower-frame-rate variants of a sequence (development protocol).
//! - [`run`]: feeding a whole MOTChallenge detection file through a tracker (with appearance
//!   features per frame from a [`run::FeatureSource`] for a [`FeatureTracker`]), and offline
//!   interpolation across short gaps.
//!
//! After warm-up none of the trackers allocates per frame: every buffer is sized once from the
//! configured capacity (and grows only if a frame exceeds it).

pub mod assign;
pub mod boxes;
pub mod bytetrack;
pub mod cmc;
pub mod deepsort;
mod gallery;
pub mod iou;
pub mod kalman;
pub mod ocsort;
pub mod run;
pub mod sort;
pub mod variants;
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

    /// A frame that was never observed (dropped before it reached the tracker). By default an
    /// empty [`update`](Self::update) whose rows are discarded; the ViBe tracker keeps its
    /// tentative tracks instead ([`ViBeTracker::skip_frame`]).
    fn skip(&mut self, frame: u32) {
        let _ = self.update(frame, &[]);
    }

    /// The image moved by `motion` since the last frame (call before the next
    /// [`update`](Self::update)): an image-space tracker moves its tracks with it. By default
    /// nothing (the baselines as published; a ground-plane tracker's positions are metres).
    fn compensate(&mut self, motion: &cmc::ImageMotion) {
        let _ = motion;
    }

    /// True when an empty frame would change nothing: the tracker holds no track of any kind
    /// (and is past any start-up rule that counts frames). A run over a file then jumps to the
    /// next frame with detections instead of feeding every empty frame (a detection at frame
    /// 4 294 967 295 must not cost four billion updates). False by default: every frame is fed.
    fn idle(&self) -> bool {
        false
    }
}

/// A tracker fed one frame at a time with an appearance feature per detection (the ViBe tracker,
/// Deep SORT): `features` holds the tracker's `feature_dim` numbers per detection, row after
/// row; features of another length (or none) make the frame run without appearance.
pub trait FeatureTracker {
    /// Track one frame's detections with their features (frames in increasing order, every
    /// frame); returns the rows this call reports, as [`FrameTracker::update`].
    fn update_with_features(&mut self, frame: u32, detections: &[Detection], features: &[f32]) -> &[Track];

    /// The length of a feature this tracker was configured for (0: it uses none).
    fn feature_dim(&self) -> usize;

    /// As [`FrameTracker::compensate`] (by default nothing).
    fn compensate(&mut self, motion: &cmc::ImageMotion) {
        let _ = motion;
    }

    /// As [`FrameTracker::idle`].
    fn idle(&self) -> bool {
        false
    }
}

impl<P: Projector> FeatureTracker for ViBeTracker<P> {
    fn update_with_features(&mut self, frame: u32, detections: &[Detection], features: &[f32]) -> &[Track] {
        ViBeTracker::update_with_features(self, frame, detections, features)
    }

    fn feature_dim(&self) -> usize {
        self.config().feature_dim
    }

    fn compensate(&mut self, motion: &cmc::ImageMotion) {
        ViBeTracker::compensate(self, motion);
    }

    fn idle(&self) -> bool {
        FrameTracker::idle(self)
    }
}

impl FeatureTracker for deepsort::DeepSortTracker {
    fn update_with_features(&mut self, frame: u32, detections: &[Detection], features: &[f32]) -> &[Track] {
        deepsort::DeepSortTracker::update_with_features(self, frame, detections, features)
    }

    fn feature_dim(&self) -> usize {
        self.config().feature_dim
    }

    fn idle(&self) -> bool {
        FrameTracker::idle(self)
    }
}

/// How many rows a track remembers before it is confirmed (the ViBe tracker: or, born on a box
/// cut by the image border, before its first whole box has settled; 96 frames is 6.4 s at 15 Hz).
pub const HISTORY: usize = 96;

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
