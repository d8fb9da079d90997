//! Message layouts shared between processes: plain `#[repr(C)]` data with a fixed capacity, so a
//! sample is loaned from shared memory once and never allocates.

use iceoryx2::prelude::ZeroCopySend;
use vibe_shared::{BBox, RoadUserClass};

/// Most detections one frame can carry; the detector keeps the highest scores beyond this.
pub const MAX_DETECTIONS: usize = 256;
/// Most tracks one frame can carry.
pub const MAX_TRACKS: usize = 256;

/// Class code for "unknown" in message layouts.
pub const NO_CLASS: u8 = u8::MAX;

/// One detection as it travels between stages.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct DetectionMsg {
    /// Box in pixels: top-left x, y and size w, h.
    pub bbox: [f32; 4],
    pub score: f32,
    /// Ground point in metres (NaN when no camera is configured).
    pub ground: [f32; 2],
    /// `RoadUserClass::code()`, or [`NO_CLASS`].
    pub class: u8,
    pub _pad: [u8; 3],
    /// Index of the appearance embedding in the frame's embedding block (u32::MAX: none).
    pub embedding: u32,
}

impl DetectionMsg {
    /// The message for a box of a class.
    pub fn new(bbox: BBox, score: f32, class: Option<RoadUserClass>) -> Self {
        Self {
            bbox: [bbox.x as f32, bbox.y as f32, bbox.w as f32, bbox.h as f32],
            score,
            ground: [f32::NAN; 2],
            class: class.map_or(NO_CLASS, RoadUserClass::code),
            _pad: [0; 3],
            embedding: u32::MAX,
        }
    }

    /// The class, if known.
    pub fn class(&self) -> Option<RoadUserClass> {
        RoadUserClass::from_code(self.class as i64)
    }

    /// The box in pixels.
    pub fn bbox(&self) -> BBox {
        BBox::new(self.bbox[0] as f64, self.bbox[1] as f64, self.bbox[2] as f64, self.bbox[3] as f64)
    }
}

/// Batch flag: the stream ended after the previous batch; this batch carries no items.
pub const FLAG_END: u32 = 1;
/// Batch / frame flag: the source is live (timestamps are wall-clock time since the Unix epoch;
/// for a file they are the presentation time from the start of the file).
pub const FLAG_LIVE: u32 = 2;

/// All detections of one frame.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub struct DetectionBatch {
    /// Frame sequence number from the source (0-based).
    pub frame: u64,
    /// Capture time in nanoseconds: since the Unix epoch for a live source, from the start of
    /// the file for a file ([`FLAG_LIVE`]).
    pub timestamp_ns: u64,
    /// How many entries of `items` are valid.
    pub len: u32,
    /// Detections the detector had to leave out because the batch was full.
    pub overflow: u32,
    /// [`FLAG_END`], [`FLAG_LIVE`].
    pub flags: u32,
    /// Batches this publisher sent before this one (a gap in `seq` is a dropped batch).
    pub seq: u32,
    /// The source's frame rate in mHz (0: unknown), as [`FrameHeader::frame_rate_mhz`]: frame
    /// numbers count the source's frames, so a gap in `frame` is frames that never arrived
    /// (dropped, or skipped by pacing) and lasted `gap / rate`.
    pub frame_rate_mhz: u32,
    pub _reserved: u32,
    /// Identity of the source stream (a hash of the file, or the start time of a live run).
    pub stream: u64,
    /// Wall-clock time (ns since the Unix epoch) at which the source published the frame: the
    /// start of the end-to-end latency.
    pub sent_ns: u64,
    pub items: [DetectionMsg; MAX_DETECTIONS],
}

impl Default for DetectionBatch {
    fn default() -> Self {
        Self {
            frame: 0,
            timestamp_ns: 0,
            len: 0,
            overflow: 0,
            flags: 0,
            seq: 0,
            frame_rate_mhz: 0,
            _reserved: 0,
            stream: 0,
            sent_ns: 0,
            items: [DetectionMsg::default(); MAX_DETECTIONS],
        }
    }
}

impl DetectionBatch {
    /// The valid detections.
    pub fn as_slice(&self) -> &[DetectionMsg] {
        &self.items[..(self.len as usize).min(MAX_DETECTIONS)]
    }

    /// Empties the batch for a new frame (keeps the memory).
    pub fn clear(&mut self, frame: u64, timestamp_ns: u64) {
        self.frame = frame;
        self.timestamp_ns = timestamp_ns;
        self.len = 0;
        self.overflow = 0;
    }

    /// Appends a detection; returns false (and counts it) when the batch is full.
    pub fn push(&mut self, det: DetectionMsg) -> bool {
        match self.items.get_mut(self.len as usize) {
            Some(slot) => {
                *slot = det;
                self.len += 1;
                true
            }
            None => {
                self.overflow += 1;
                false
            }
        }
    }
}

/// One confirmed track as it travels to the exporter.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct TrackMsg {
    pub id: u32,
    /// `RoadUserClass::code()`, or [`NO_CLASS`].
    pub class: u8,
    pub _pad: [u8; 3],
    pub bbox: [f32; 4],
    /// Ground position (m) and velocity (m/s); NaN without a camera.
    pub ground: [f32; 2],
    pub velocity: [f32; 2],
    /// The frame (0-based source index) this row describes: earlier than the batch's frame for
    /// the rows a track had before its confirmation.
    pub frame: u64,
    /// Capture time of that frame (as [`DetectionBatch::timestamp_ns`]).
    pub timestamp_ns: u64,
}

/// All confirmed tracks of one frame.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub struct TrackBatch {
    pub frame: u64,
    pub timestamp_ns: u64,
    pub len: u32,
    pub overflow: u32,
    /// As [`DetectionBatch::flags`].
    pub flags: u32,
    /// As [`DetectionBatch::seq`], for this publisher.
    pub seq: u32,
    /// As [`DetectionBatch::stream`].
    pub stream: u64,
    /// As [`DetectionBatch::sent_ns`].
    pub sent_ns: u64,
    pub items: [TrackMsg; MAX_TRACKS],
}

impl Default for TrackBatch {
    fn default() -> Self {
        Self {
            frame: 0,
            timestamp_ns: 0,
            len: 0,
            overflow: 0,
            flags: 0,
            seq: 0,
            stream: 0,
            sent_ns: 0,
            items: [TrackMsg::default(); MAX_TRACKS],
        }
    }
}

impl TrackBatch {
    /// The valid rows.
    pub fn as_slice(&self) -> &[TrackMsg] {
        &self.items[..(self.len as usize).min(MAX_TRACKS)]
    }

    /// Appends a row; returns false (and counts it) when the batch is full.
    pub fn push(&mut self, row: TrackMsg) -> bool {
        match self.items.get_mut(self.len as usize) {
            Some(slot) => {
                *slot = row;
                self.len += 1;
                true
            }
            None => {
                self.overflow += 1;
                false
            }
        }
    }
}

/// The user header of a frame sample on the frames service; the payload is the BGR pixel
/// slice (`height` rows of `width × 3` bytes, no padding).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct FrameHeader {
    /// 0-based index of the frame in its source.
    pub frame: u64,
    /// Capture time in ns (as [`DetectionBatch::timestamp_ns`]).
    pub timestamp_ns: u64,
    /// Wall-clock publish time, ns since the Unix epoch.
    pub sent_ns: u64,
    /// Identity of the source stream.
    pub stream: u64,
    /// Frames the file declares (0: unknown or live).
    pub declared_frames: u64,
    pub width: u32,
    pub height: u32,
    /// [`FLAG_END`], [`FLAG_LIVE`].
    pub flags: u32,
    /// Frames this publisher sent before this one.
    pub seq: u32,
    /// The source's own frame rate in mHz (0: unknown): the rate `frame` counts at (frames
    /// skipped by `source.rate_hz` pacing still count).
    pub frame_rate_mhz: u32,
    pub _reserved: u32,
}

impl FrameHeader {
    /// The frame rate (Hz) of a rate in mHz, if known.
    pub fn rate_hz(mhz: u32) -> Option<f64> {
        (mhz > 0).then(|| f64::from(mhz) / 1000.0)
    }

    /// A frame rate (Hz) in mHz (0 for an unknown or absurd rate).
    pub fn rate_mhz(hz: f64) -> u32 {
        if hz.is_finite() && hz > 0.0 && hz < 4.0e6 {
            (hz * 1000.0).round() as u32
        } else {
            0
        }
    }

    /// Bytes of pixels the header describes (BGR, 3 bytes a pixel).
    pub fn pixel_bytes(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batch_counts_overflow() {
        let mut b = DetectionBatch::default();
        b.clear(7, 1);
        for i in 0..MAX_DETECTIONS + 3 {
            b.push(DetectionMsg::new(BBox::new(i as f64, 0.0, 1.0, 1.0), 0.5, Some(RoadUserClass::Car)));
        }
        assert_eq!(b.as_slice().len(), MAX_DETECTIONS);
        assert_eq!(b.overflow, 3);
        assert_eq!(b.as_slice()[5].bbox().x, 5.0);
        assert_eq!(b.as_slice()[0].class(), Some(RoadUserClass::Car));
    }

    #[test]
    fn frame_rates_travel_in_millihertz() {
        assert_eq!(FrameHeader::rate_mhz(10.0), 10_000);
        assert_eq!(FrameHeader::rate_mhz(29.97), 29_970);
        assert_eq!(FrameHeader::rate_hz(29_970), Some(29.97));
        for bad in [0.0, -5.0, f64::NAN, f64::INFINITY, 1e9] {
            assert_eq!(FrameHeader::rate_mhz(bad), 0, "{bad}");
        }
        assert_eq!(FrameHeader::rate_hz(0), None);
    }
}
