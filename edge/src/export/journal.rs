//! The exporter's commit journal (`exporter.journal`): one checksummed line per durable commit
//! ([`Commit`]), of which the last good one is the folder's state after a crash.

use std::fmt::Write as _;
use std::path::Path;

/// Name of the commit journal in the export folder.
pub const JOURNAL: &str = "exporter.journal";
/// Journal record version: `v2` adds the detections file's committed length; `v1` records
/// (written before it existed) still read, with no detections file.
const VERSION: &str = "v2";
const VERSION_1: &str = "v1";

/// One durable commit: the journal's record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Commit {
    /// Hour of the open files (timestamp / 1 h).
    pub hour: u64,
    /// Whether the stream is live (file names carry the UTC date).
    pub live: bool,
    /// Stream identity of the last committed batch.
    pub stream: u64,
    /// Frame of the last committed batch: the watermark.
    pub frame: u64,
    /// Publisher (tracker) identity of the last committed batch.
    pub origin: u128,
    /// Committed length of the open trajectory partial file (0: none).
    pub csv_len: u64,
    /// Committed length of the open MOT partial file (0: none).
    pub mot_len: u64,
    /// Committed length of the open detections partial file (0: none).
    pub det_len: u64,
    /// Offset added to the tracker's ids.
    pub offset: u32,
    /// Largest id written so far.
    pub max_id: u32,
    /// Rows acknowledged in all, over the life of this folder.
    pub rows: u64,
    /// The stream ended and its files are final.
    pub done: bool,
}

impl Commit {
    pub(super) fn line(&self) -> String {
        let mut out = String::with_capacity(160);
        self.write_line(&mut out);
        out
    }

    /// The record into `out` (cleared first; no allocation once it has the capacity).
    pub(super) fn write_line(&self, out: &mut String) {
        out.clear();
        let _ = write!(
            out,
            "{VERSION} {} {} {:016x} {} {:032x} {} {} {} {} {} {} {}",
            self.hour,
            u8::from(self.live),
            self.stream,
            self.frame,
            self.origin,
            self.csv_len,
            self.mot_len,
            self.det_len,
            self.offset,
            self.max_id,
            self.rows,
            u8::from(self.done)
        );
        let crc = fnv1a32(out.as_bytes());
        let _ = writeln!(out, " {crc:08x}");
    }

    pub(super) fn parse(line: &str) -> Option<Self> {
        let (body, crc) = line.rsplit_once(' ')?;
        if u32::from_str_radix(crc, 16).ok()? != fnv1a32(body.as_bytes()) {
            return None;
        }
        let mut f: Vec<&str> = body.split(' ').collect();
        match (f.first().copied(), f.len()) {
            (Some(VERSION), 13) => {}
            // a v1 record: no detections file
            (Some(VERSION_1), 12) => f.insert(8, "0"),
            _ => return None,
        }
        Some(Self {
            hour: f[1].parse().ok()?,
            live: f[2] == "1",
            stream: u64::from_str_radix(f[3], 16).ok()?,
            frame: f[4].parse().ok()?,
            origin: u128::from_str_radix(f[5], 16).ok()?,
            csv_len: f[6].parse().ok()?,
            mot_len: f[7].parse().ok()?,
            det_len: f[8].parse().ok()?,
            offset: f[9].parse().ok()?,
            max_id: f[10].parse().ok()?,
            rows: f[11].parse().ok()?,
            done: f[12] == "1",
        })
    }
}

/// FNV-1a, 32 bits: the journal's checksum and the file streams' identity.
pub fn fnv1a32(bytes: &[u8]) -> u32 {
    bytes.iter().fold(0x811c_9dc5u32, |h, &b| (h ^ u32::from(b)).wrapping_mul(0x0100_0193))
}

/// FNV-1a, 64 bits.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}

/// The last good commit of a folder's journal, read only (for the source's resume point).
pub fn read_watermark(dir: &Path) -> Option<Commit> {
    let text = std::fs::read(dir.join(JOURNAL)).ok()?;
    last_record(&text).map(|(c, _)| c)
}

/// The last record with a good checksum and the byte length up to the end of its line.
pub(super) fn last_record(text: &[u8]) -> Option<(Commit, usize)> {
    let mut best = None;
    let mut start = 0;
    while let Some(nl) = text[start..].iter().position(|&b| b == b'\n') {
        let end = start + nl;
        if let Some(c) = std::str::from_utf8(&text[start..end]).ok().and_then(Commit::parse) {
            best = Some((c, end + 1));
        }
        start = end + 1;
    }
    best
}
