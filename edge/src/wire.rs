//! Message layouts shared between processes: plain `#[repr(C)]` data with a fixed capacity, so a
//! sample is loaned from shared memory once and never allocates.

use iceoryx2::prelude::ZeroCopySend;
use vibe_shared::{BBox, Detection, RoadUserClass};

/// Most detections one frame can carry; the detector keeps the highest scores beyond this.
pub const MAX_DETECTIONS: usize = 256;
/// Most tracks one frame can carry.
pub const MAX_TRACKS: usize = 256;
/// Longest appearance embedding a [`DetectionBatch`] carries (floats per detection); a model
/// with longer embeddings is rejected at start. With [`MAX_DETECTIONS`] the block is
/// 256 × 128 × 4 B = 128 KiB a batch: at the default `batch_buffer` of 64 and four subscriber
/// slots the detector's iceoryx2 data segment is about 37 MB of `/dev/shm`.
pub const MAX_EMBEDDING_DIM: usize = 128;
/// Floats in a batch's embedding block.
pub const EMBEDDING_BLOCK: usize = MAX_DETECTIONS * MAX_EMBEDDING_DIM;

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

    /// The detection it carries, on MOT frame `frame` (1-based), without a ground point (the
    /// tracker projects boxes itself).
    pub fn detection(&self, frame: u32) -> Detection {
        Detection { frame, bbox: self.bbox(), score: f64::from(self.score), class: self.class(), ground: None }
    }
}

/// Batch flag: the stream ended after the previous batch; this batch carries no items.
pub const FLAG_END: u32 = 1;
/// Batch / frame flag: the source is live (timestamps are wall-clock time since the Unix epoch;
/// for a file they are the presentation time from the start of the file).
pub const FLAG_LIVE: u32 = 2;

/// What every batch says about itself, ahead of its items: one `#[repr(C)]` layout for the
/// detection and the track batches, copied from stage to stage by [`BatchHeader::relay`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct BatchHeader {
    /// Frame sequence number from the source (0-based).
    pub frame: u64,
    /// Capture time in nanoseconds: since the Unix epoch for a live source, from the start of
    /// the file for a file ([`FLAG_LIVE`]).
    pub timestamp_ns: u64,
    /// Identity of the source stream (a hash of the file, or the start time of a live run).
    pub stream: u64,
    /// Wall-clock time (ns since the Unix epoch) at which the source published the frame: the
    /// start of the end-to-end latency.
    pub sent_ns: u64,
    /// [`FLAG_END`], [`FLAG_LIVE`].
    pub flags: u32,
    /// Batches this publisher sent before this one (a gap in `seq` is a dropped batch).
    pub seq: u32,
}

impl BatchHeader {
    /// The header of the batch made from a frame, as publisher's batch number `seq`.
    pub fn of_frame(frame: &FrameHeader, seq: u32) -> Self {
        Self {
            frame: frame.frame,
            timestamp_ns: frame.timestamp_ns,
            stream: frame.stream,
            sent_ns: frame.sent_ns,
            flags: frame.flags,
            seq,
        }
    }

    /// The same frame passed on by the next stage, as its batch number `seq`.
    pub fn relay(&self, seq: u32) -> Self {
        Self { seq, ..*self }
    }

    /// The end marker after frame `frame` of `stream` (flags kept, [`FLAG_END`] added), as batch
    /// number `seq`: no capture or publish time.
    pub fn end(frame: u64, stream: u64, flags: u32, seq: u32) -> Self {
        Self { frame, stream, flags: flags | FLAG_END, seq, ..Self::default() }
    }

    /// Whether this batch ends the stream.
    pub fn is_end(&self) -> bool {
        self.flags & FLAG_END != 0
    }
}

/// All detections of one frame.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub struct DetectionBatch {
    /// Frame, times, stream, flags and sequence number.
    pub header: BatchHeader,
    /// How many entries of `items` are valid.
    pub len: u32,
    /// Detections the detector had to leave out because the batch was full.
    pub overflow: u32,
    /// The source's frame rate in mHz (0: unknown), as [`FrameHeader::frame_rate_mhz`]: frame
    /// numbers count the source's frames, so a gap in `frame` is frames that never arrived
    /// (dropped, or skipped by pacing) and lasted `gap / rate`.
    pub frame_rate_mhz: u32,
    /// Floats per embedding in `embeddings` (0: this batch carries none).
    pub embedding_dim: u32,
    pub items: [DetectionMsg; MAX_DETECTIONS],
    /// The appearance embeddings: embedding `k` is `embeddings[k × dim .. (k + 1) × dim]`
    /// (`dim` = `embedding_dim`), and a detection names its own in [`DetectionMsg::embedding`].
    pub embeddings: [f32; EMBEDDING_BLOCK],
}

impl Default for DetectionBatch {
    fn default() -> Self {
        Self {
            header: BatchHeader::default(),
            len: 0,
            overflow: 0,
            frame_rate_mhz: 0,
            embedding_dim: 0,
            items: [DetectionMsg::default(); MAX_DETECTIONS],
            embeddings: [0.0; EMBEDDING_BLOCK],
        }
    }
}

impl DetectionBatch {
    /// The valid detections.
    pub fn as_slice(&self) -> &[DetectionMsg] {
        &self.items[..(self.len as usize).min(MAX_DETECTIONS)]
    }

    /// Empties the batch for a new frame (keeps the memory): `header` and no detections.
    pub fn clear(&mut self, header: BatchHeader) {
        self.header = header;
        self.len = 0;
        self.overflow = 0;
        self.embedding_dim = 0;
    }

    /// Initialises a batch in place (a sample loaned from shared memory) to the all-zero
    /// batch, which is [`DetectionBatch::default`], without building the 140 KB value on the
    /// stack first.
    pub fn init_zeroed(slot: &mut std::mem::MaybeUninit<Self>) -> &mut Self {
        // SAFETY: every field is an integer, a float or an array of them (`DetectionMsg`
        // likewise), for which all-zero bytes are a valid value; `write_bytes` initialises the
        // whole struct, padding included.
        unsafe {
            std::ptr::write_bytes(slot.as_mut_ptr(), 0, 1);
            slot.assume_init_mut()
        }
    }

    /// Stores the embeddings of the valid detections, `dim` floats each in detection order
    /// (`features.len()` = `len × dim`), and points each detection at its own. False (and
    /// nothing stored) when `dim` is 0 or above [`MAX_EMBEDDING_DIM`] or the length does not fit.
    pub fn set_embeddings(&mut self, dim: usize, features: &[f32]) -> bool {
        let n = self.as_slice().len();
        if dim == 0 || dim > MAX_EMBEDDING_DIM || features.len() != n * dim {
            return false;
        }
        self.embeddings[..n * dim].copy_from_slice(features);
        for (k, d) in self.items[..n].iter_mut().enumerate() {
            d.embedding = k as u32;
        }
        self.embedding_dim = dim as u32;
        true
    }

    /// The embedding of detection `i`, if it has one.
    pub fn embedding(&self, i: usize) -> Option<&[f32]> {
        let dim = self.embedding_dim as usize;
        let k = self.as_slice().get(i)?.embedding as usize;
        if dim == 0 || dim > MAX_EMBEDDING_DIM {
            return None;
        }
        self.embeddings.get(k * dim..(k + 1) * dim)
    }

    /// Every valid detection's embedding, row after row in detection order (what
    /// `ViBeTracker::update_with_features` takes), when each detection has its own in order;
    /// `None` when the batch carries no embeddings (or not one per detection).
    pub fn features(&self) -> Option<&[f32]> {
        let dim = self.embedding_dim as usize;
        let items = self.as_slice();
        if dim == 0 || dim > MAX_EMBEDDING_DIM || items.is_empty() {
            return None;
        }
        items.iter().enumerate().all(|(k, d)| d.embedding as usize == k).then(|| &self.embeddings[..items.len() * dim])
    }

    /// Appends a detection; returns false (and counts it) when the batch is full.
    pub fn push(&mut self, det: DetectionMsg) -> bool {
        push_fixed(&mut self.items, &mut self.len, &mut self.overflow, det)
    }
}

/// One confirmed track as it travels to the exporter.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct TrackMsg {
    pub id: u32,
    /// `RoadUserClass::code()`, or [`NO_CLASS`].
    pub class: u8,
    /// 1 when the row was filled in (interpolated), not matched to a detection; 0 observed.
    pub filled: u8,
    pub _pad: [u8; 2],
    pub bbox: [f32; 4],
    /// Ground position (m) and velocity (m/s); NaN without a camera.
    pub ground: [f32; 2],
    pub velocity: [f32; 2],
    /// 1-σ of the ground position (m, from the tracker's Kalman covariance); NaN when unknown.
    pub sigma_m: f32,
    pub _pad2: [u8; 4],
    /// The frame (0-based source index) this row describes: earlier than the batch's frame for
    /// the rows a track had before its confirmation.
    pub frame: u64,
    /// Capture time of that frame (as [`BatchHeader::timestamp_ns`]).
    pub timestamp_ns: u64,
}

impl Default for TrackMsg {
    fn default() -> Self {
        Self {
            id: 0,
            class: NO_CLASS,
            filled: 0,
            _pad: [0; 2],
            bbox: [0.0; 4],
            ground: [f32::NAN; 2],
            velocity: [f32::NAN; 2],
            sigma_m: f32::NAN,
            _pad2: [0; 4],
            frame: 0,
            timestamp_ns: 0,
        }
    }
}

/// All confirmed tracks of one frame.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub struct TrackBatch {
    /// As [`DetectionBatch::header`], for this publisher.
    pub header: BatchHeader,
    pub len: u32,
    pub overflow: u32,
    pub items: [TrackMsg; MAX_TRACKS],
}

impl Default for TrackBatch {
    fn default() -> Self {
        Self { header: BatchHeader::default(), len: 0, overflow: 0, items: [TrackMsg::default(); MAX_TRACKS] }
    }
}

impl TrackBatch {
    /// The valid rows.
    pub fn as_slice(&self) -> &[TrackMsg] {
        &self.items[..(self.len as usize).min(MAX_TRACKS)]
    }

    /// Appends a row; returns false (and counts it) when the batch is full.
    pub fn push(&mut self, row: TrackMsg) -> bool {
        push_fixed(&mut self.items, &mut self.len, &mut self.overflow, row)
    }
}

/// The user header of a frame sample on the frames service; the payload is the BGR pixel
/// slice (`height` rows of `width × 3` bytes, no padding).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct FrameHeader {
    /// 0-based index of the frame in its source.
    pub frame: u64,
    /// Capture time in ns (as [`BatchHeader::timestamp_ns`]).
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

/// Appends `item` at `len` in a fixed-capacity batch; when full, counts it in `overflow` instead.
fn push_fixed<T>(items: &mut [T], len: &mut u32, overflow: &mut u32, item: T) -> bool {
    match items.get_mut(*len as usize) {
        Some(slot) => {
            *slot = item;
            *len += 1;
            true
        }
        None => {
            *overflow += 1;
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_message_carries_its_detection() {
        let m = DetectionMsg::new(BBox::new(10.0, 20.0, 30.0, 40.0), 0.75, Some(RoadUserClass::Bus));
        let d = m.detection(12);
        assert_eq!(
            (d.frame, d.bbox, d.score, d.class, d.ground),
            (12, BBox::new(10.0, 20.0, 30.0, 40.0), 0.75, Some(RoadUserClass::Bus), None)
        );
        assert_eq!(DetectionMsg::new(BBox::new(0.0, 0.0, 1.0, 1.0), 0.5, None).detection(1).class, None);
    }

    #[test]
    fn batch_counts_overflow() {
        let mut b = DetectionBatch::default();
        b.clear(BatchHeader { frame: 7, timestamp_ns: 1, ..BatchHeader::default() });
        for i in 0..MAX_DETECTIONS + 3 {
            b.push(DetectionMsg::new(BBox::new(i as f64, 0.0, 1.0, 1.0), 0.5, Some(RoadUserClass::Car)));
        }
        assert_eq!(b.as_slice().len(), MAX_DETECTIONS);
        assert_eq!(b.overflow, 3);
        assert_eq!(b.as_slice()[5].bbox().x, 5.0);
        assert_eq!(b.as_slice()[0].class(), Some(RoadUserClass::Car));
    }

    #[test]
    fn embeddings_travel_in_the_batch() {
        let mut slot = std::mem::MaybeUninit::<DetectionBatch>::uninit();
        let b = DetectionBatch::init_zeroed(&mut slot);
        assert_eq!(b.len, 0);
        assert_eq!(b.items[3], DetectionMsg::default());
        assert!(b.features().is_none(), "an empty batch has none");
        b.clear(BatchHeader { frame: 3, ..BatchHeader::default() });
        for i in 0..3 {
            b.push(DetectionMsg::new(BBox::new(f64::from(i), 0.0, 1.0, 1.0), 0.5, Some(RoadUserClass::Pedestrian)));
        }
        assert!(b.features().is_none() && b.embedding(0).is_none(), "pushed without embeddings");
        let f: Vec<f32> = (0..6).map(|x| x as f32).collect();
        assert!(!b.set_embeddings(2, &f[..4]), "one row short");
        assert!(!b.set_embeddings(MAX_EMBEDDING_DIM + 1, &vec![0.0; 3 * (MAX_EMBEDDING_DIM + 1)]));
        assert!(b.features().is_none());
        assert!(b.set_embeddings(2, &f));
        assert_eq!(b.features(), Some(&f[..]));
        assert_eq!(b.embedding(2), Some(&[4.0, 5.0][..]));
        assert_eq!(b.as_slice()[1].embedding, 1);
        // a detection without its own embedding: no per-detection block for the tracker
        b.items[1].embedding = u32::MAX;
        assert!(b.features().is_none() && b.embedding(1).is_none());
        // a new frame forgets them
        b.clear(BatchHeader { frame: 4, ..BatchHeader::default() });
        assert_eq!(b.embedding_dim, 0);
    }

    #[test]
    fn one_header_travels_from_frame_to_tracks() {
        let frame = FrameHeader {
            frame: 41,
            timestamp_ns: 7,
            sent_ns: 9,
            stream: 3,
            flags: FLAG_LIVE,
            seq: 100,
            frame_rate_mhz: 25_000,
            ..FrameHeader::default()
        };
        let det = BatchHeader::of_frame(&frame, 5);
        assert_eq!(det, BatchHeader { frame: 41, timestamp_ns: 7, stream: 3, sent_ns: 9, flags: FLAG_LIVE, seq: 5 });
        let tracks = det.relay(8);
        assert_eq!(tracks, BatchHeader { seq: 8, ..det });
        assert!(!tracks.is_end());
        let end = BatchHeader::end(41, 3, tracks.flags, 9);
        assert!(end.is_end() && end.flags & FLAG_LIVE != 0, "the end keeps the live flag");
        assert_eq!((end.frame, end.stream, end.seq, end.timestamp_ns, end.sent_ns), (41, 3, 9, 0, 0));
        // both batches carry the same header first, at the same place
        assert_eq!(std::mem::offset_of!(DetectionBatch, header), 0);
        assert_eq!(std::mem::offset_of!(TrackBatch, header), 0);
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
