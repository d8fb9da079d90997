//! The edge stages talk over iceoryx2 services (names as in ARCHITECTURE.md); this module holds
//! the fixed-capacity `#[repr(C)]` messages they exchange.

pub mod messages;

/// Service carrying frames (header + pixels loaned from shared memory).
pub const FRAMES_SERVICE: &str = "vibe/frames";
/// Service carrying one [`messages::DetectionBatch`] per frame.
pub const DETECTIONS_SERVICE: &str = "vibe/detections";
/// Service carrying one [`messages::TrackBatch`] per frame.
pub const TRACKS_SERVICE: &str = "vibe/tracks";
