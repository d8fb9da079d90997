//! The disk budget on a real small filesystem: a 4 MB tmpfs mounted for the test (root only; CI
//! runs as root), filled by the exporter with hour after hour of rows until `min_free_gb` triggers.
//! Shipped files go first, then the oldest unshipped ones; the hour being written is never
//! touched, every kept file holds every row of its hour, and the journal stays consistent.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use vibe_edge::export::budget::{marker, Budget};
use vibe_edge::export::{read_watermark, ExportOptions, Exporter};
use vibe_edge::wire::{BatchHeader, TrackBatch, TrackMsg};
use vibe_shared::formats::trajectory::read_trajectories;

const STREAM: u64 = 0xb0d6e7;
const HOURS: u64 = 40;
const BATCHES: u64 = 60;
const ROWS: u32 = 40;

/// The tmpfs, unmounted whatever happens to the test.
struct Mount(PathBuf);

impl Drop for Mount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

fn batch(hour: u64, b: u64) -> TrackBatch {
    let frame = hour * BATCHES + b;
    let ts = hour * 3_600_000_000_000 + b * 1_000_000_000;
    let mut t = TrackBatch {
        header: BatchHeader { frame, timestamp_ns: ts, stream: STREAM, ..Default::default() },
        ..Default::default()
    };
    for k in 0..ROWS {
        t.push(TrackMsg {
            id: 1 + k,
            class: 3,
            bbox: [k as f32, 0.0, 20.0, 50.0],
            ground: [b as f32 * 0.5, k as f32 * 2.0],
            velocity: [7.5, 0.0],
            frame,
            timestamp_ns: ts,
            ..Default::default()
        });
    }
    t
}

fn hour_path(dir: &Path, hour: u64) -> PathBuf {
    dir.join(vibe_edge::export::hour_file("trajectories", "csv", false, STREAM, hour))
}

#[test]
fn a_full_disk_loses_shipped_files_first_and_never_a_kept_row() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        assert!(!vibe_shared::testdata::in_ci(), "CI runs as root: the budget must be tested on a real filesystem");
        eprintln!("skipped: mounting a tmpfs needs root");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let fs = tmp.path().join("fs");
    std::fs::create_dir(&fs).unwrap();
    let ok = Command::new("mount").args(["-t", "tmpfs", "-o", "size=4m", "tmpfs"]).arg(&fs).status().unwrap();
    assert!(ok.success(), "mount -t tmpfs failed");
    let _mount = Mount(fs.clone());
    let dir = fs.join("exports");
    let min_free = 1_200_000u64;
    let options = ExportOptions {
        trajectories: true,
        mot: false,
        mot_detections: false,
        fsync_interval: Duration::ZERO,
        budget: Budget { max_bytes: None, min_free_bytes: Some(min_free) },
    };
    let mut e = Exporter::open(&dir, options).unwrap();
    let mut hour_bytes = 0;
    for hour in 0..HOURS {
        for b in 0..BATCHES {
            e.push(&batch(hour, b), 7).unwrap_or_else(|err| panic!("hour {hour} batch {b}: {err:#}"));
        }
        if hour == 5 {
            // the trainer has these two already (vibe-edge ship's markers)
            for h in [2, 3] {
                std::fs::write(marker(&hour_path(&dir, h)), b"").unwrap();
            }
            hour_bytes = std::fs::metadata(hour_path(&dir, 0)).unwrap().len();
        }
    }
    e.push(&TrackBatch { header: BatchHeader::end(HOURS * BATCHES, STREAM, 0, 0), ..Default::default() }, 7).unwrap();
    let s = e.stats();
    assert!(hour_bytes > 100_000, "an hour is {hour_bytes} bytes");
    assert_eq!(s.deleted[0], 0, "no max_disk_gb: nothing deleted for the budget");
    assert_eq!(s.deleted[1], 2, "both shipped files went: {:?}", s.deleted);
    assert!(s.deleted[2] > 0, "the disk filled: unshipped files went too ({:?})", s.deleted);
    // what is left: the newest hours, contiguous; the shipped ones went before any older unshipped
    let kept: Vec<u64> = (0..HOURS).filter(|&h| hour_path(&dir, h).exists()).collect();
    let first = kept[0];
    assert_eq!(kept, (first..HOURS).collect::<Vec<_>>(), "the oldest went first");
    assert!(first > 4, "{kept:?}");
    assert_eq!(s.deleted[2], first - 2, "hours 0, 1 and 4..{first} were unshipped");
    for h in &kept {
        let t = read_trajectories(&hour_path(&dir, *h)).unwrap();
        assert_eq!(t.rows.len() as u64, BATCHES * u64::from(ROWS), "hour {h} lost rows");
        let frames: Vec<u64> = t.points().map(|p| u64::from(p.frame_id - 1)).collect();
        assert!(frames.iter().all(|&f| f / BATCHES == *h), "hour {h} holds another hour's rows");
    }
    for h in [2, 3] {
        assert!(!marker(&hour_path(&dir, h)).exists(), "the marker of hour {h} went with its file");
    }
    // the journal is whole: the stream is done and every row was acknowledged
    let wm = read_watermark(&dir).unwrap();
    assert!(wm.done && wm.rows == HOURS * BATCHES * u64::from(ROWS), "{wm:?}");
    let free = vibe_edge::export::budget::free_bytes(&dir).unwrap();
    assert!(free + hour_bytes >= min_free, "free {free} B, an hour {hour_bytes} B, min {min_free} B");
}
