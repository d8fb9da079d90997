//! The exporter survives `kill -9`: a child process exports synthetic track batches and their
//! detections (spanning three hours, so files are completed and renamed on the way) and is
//! killed mid-run; torn
//! writes are then added on top (half a CSV line, half a journal record). The next exporter must
//! recover, and after the same batches are delivered again the output must be byte-identical to
//! an uninterrupted run: nothing acknowledged lost, nothing duplicated.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use vibe_edge::export::{read_watermark, ExportOptions, Exporter, JOURNAL, PARTIAL};
use vibe_edge::wire::{BatchHeader, DetectionBatch, DetectionMsg, TrackBatch, TrackMsg};
use vibe_shared::formats::mot::{read_mot, MotKind};
use vibe_shared::formats::trajectory::read_trajectories;

const CHILD_ENV: &str = "VIBE_EXPORT_CRASH_CHILD_DIR";
const FRAMES: u64 = 400;
const STREAM: u64 = 0x5eed;
const ORIGIN: u128 = 42;

fn options() -> ExportOptions {
    ExportOptions {
        trajectories: true,
        mot: true,
        mot_detections: false,
        fsync_interval: Duration::ZERO,
        budget: Default::default(),
    }
}

/// Batch `frame`: three tracks (ids 1..3, a new set every 100 frames), 20 s apart, so 400
/// frames span 2.2 hours.
fn batch(frame: u64) -> TrackBatch {
    let mut b = TrackBatch {
        header: BatchHeader { frame, timestamp_ns: frame * 20_000_000_000, stream: STREAM, ..Default::default() },
        ..Default::default()
    };
    for k in 0..3u32 {
        let id = 1 + k + 3 * (frame / 100) as u32;
        b.push(TrackMsg {
            id,
            class: 3,
            bbox: [frame as f32, k as f32 * 10.0, 20.0, 50.0],
            ground: [frame as f32 * 0.1, k as f32],
            velocity: [1.0, 0.0],
            frame,
            timestamp_ns: b.header.timestamp_ns,
            ..Default::default()
        });
    }
    b
}

fn end() -> TrackBatch {
    TrackBatch { header: BatchHeader::end(FRAMES, STREAM, 0, 0), ..Default::default() }
}

/// The detections of batch `frame`: two boxes.
fn detections(frame: u64) -> DetectionBatch {
    let mut d = DetectionBatch::default();
    d.clear(BatchHeader { frame, timestamp_ns: frame * 20_000_000_000, stream: STREAM, ..Default::default() });
    for k in 0..2 {
        let b = vibe_shared::BBox::new(frame as f64, 30.0 * k as f64, 20.0, 50.0);
        d.push(DetectionMsg::new(b, 0.25 + 0.5 * k as f32, Some(vibe_shared::RoadUserClass::Pedestrian)));
    }
    d
}

fn export_all(dir: &Path, from: u64, origin: u128, mut after: impl FnMut(&Exporter, u64)) {
    let mut e = Exporter::open(dir, ExportOptions { mot_detections: true, ..options() }).expect("open");
    for f in from..FRAMES {
        e.push_with_detections(&batch(f), Some(&detections(f)), origin).expect("push");
        after(&e, f);
    }
    e.push(&end(), origin).expect("end");
}

/// Every output file of a folder (final names only), with its contents.
fn outputs(dir: &Path) -> Vec<(String, String)> {
    let mut v: Vec<(String, String)> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "csv" || x == "txt"))
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read_to_string(&p).unwrap()))
        .collect();
    v.sort();
    v
}

#[test]
fn export_child() {
    let Ok(dir) = std::env::var(CHILD_ENV) else { return };
    let stdout = std::io::stdout();
    export_all(Path::new(&dir), 0, ORIGIN, |e, f| {
        // after every push the batch is durable (fsync interval 0): say so, then go on slowly
        let mut out = stdout.lock();
        let _ = writeln!(out, "acked {f} {}", e.acked_rows());
        let _ = out.flush();
        std::thread::sleep(Duration::from_millis(3));
    });
}

fn run_child_until(dir: &Path, kill_after: u64) -> u64 {
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["export_child", "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, dir)
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn the exporter child");
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let mut last = None;
    for line in lines.by_ref() {
        let line = line.unwrap();
        if let Some(rest) = line.strip_prefix("acked ") {
            let f: u64 = rest.split(' ').next().unwrap().parse().unwrap();
            last = Some(f);
            if f >= kill_after {
                break;
            }
        }
    }
    child.kill().expect("kill -9"); // SIGKILL
    let _ = child.wait();
    last.expect("the child acknowledged something")
}

fn reference() -> Vec<(String, String)> {
    let dir = tempfile::tempdir().unwrap();
    export_all(dir.path(), 0, ORIGIN, |_, _| {});
    outputs(dir.path())
}

fn partial(dir: &Path) -> Option<PathBuf> {
    std::fs::read_dir(dir).unwrap().flatten().map(|e| e.path()).find(|p| {
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        name.starts_with("trajectories") && name.ends_with(PARTIAL)
    })
}

#[test]
fn kill_9_then_recovery_loses_and_duplicates_nothing() {
    if std::env::var(CHILD_ENV).is_ok() {
        return;
    }
    let want = reference();
    assert_eq!(
        want.len(),
        9,
        "3 hours × (CSV + MOT tracks + MOT detections): {:?}",
        want.iter().map(|w| &w.0).collect::<Vec<_>>()
    );
    for (kill_after, torn) in [(150u64, true), (260, false), (7, true)] {
        let dir = tempfile::tempdir().unwrap();
        let acked = run_child_until(dir.path(), kill_after);
        assert!(acked >= kill_after);
        let wm = read_watermark(dir.path()).expect("a commit before the kill");
        assert!(wm.frame >= acked, "watermark {} behind acknowledged frame {acked}", wm.frame);
        // what was acknowledged in the open hour, byte for byte
        let open = partial(dir.path()).expect("an open hour");
        let acked_prefix = std::fs::read(&open).unwrap()[..wm.csv_len as usize].to_vec();
        if torn {
            // a torn last line in the data file and a torn record in the journal
            std::fs::OpenOptions::new().append(true).open(&open).unwrap().write_all(b"77,123,45").unwrap();
            std::fs::OpenOptions::new()
                .append(true)
                .open(dir.path().join(JOURNAL))
                .unwrap()
                .write_all(b"v1 0 0 5eed 9")
                .unwrap();
        }
        // the next start: every batch is delivered again from the start (a replay)
        export_all(dir.path(), 0, ORIGIN, |_, _| {});
        let got = outputs(dir.path());
        assert_eq!(
            got.len(),
            want.len(),
            "kill after {kill_after}: files {:?}",
            got.iter().map(|g| &g.0).collect::<Vec<_>>()
        );
        for ((gn, gt), (wn, wt)) in got.iter().zip(&want) {
            assert_eq!(gn, wn);
            assert!(gt == wt, "kill after {kill_after}: {gn} differs from the uninterrupted run");
        }
        let name = open.file_name().unwrap().to_string_lossy().trim_end_matches(PARTIAL).to_string();
        let final_text = std::fs::read(dir.path().join(&name)).unwrap();
        assert!(final_text.starts_with(&acked_prefix), "acknowledged bytes kept as they were");
        // every file reads back (the readers reject duplicate (track, frame) rows)
        for (n, _) in &got {
            let p = dir.path().join(n);
            if n.ends_with(".csv") {
                read_trajectories(&p).unwrap();
            } else if n.starts_with("detections") {
                assert!(!read_mot(&p, MotKind::Detections).unwrap().is_empty());
            } else {
                read_mot(&p, MotKind::Tracks).unwrap();
            }
        }
        assert!(!std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .any(|e| e.path().to_string_lossy().ends_with(PARTIAL)));
    }
}

#[test]
fn a_restarted_tracker_gets_fresh_ids() {
    let dir = tempfile::tempdir().unwrap();
    let mut e = Exporter::open(dir.path(), options()).unwrap();
    for f in 0..50 {
        e.push(&batch(f), 1).unwrap();
    }
    // a new tracker process (another publisher) numbers from 1 again, mid-stream
    for f in 50..100 {
        e.push(&batch(f), 2).unwrap();
    }
    e.push(&end(), 2).unwrap();
    assert_eq!(e.stats().id_offsets, 1);
    let files = outputs(dir.path());
    let csv = dir.path().join(&files.iter().find(|f| f.0.ends_with(".csv")).unwrap().0);
    let t = read_trajectories(&csv).unwrap();
    let ids: std::collections::BTreeSet<u32> = t.points().map(|p| p.track_id).collect();
    assert_eq!(ids.into_iter().collect::<Vec<_>>(), vec![1, 2, 3, 4, 5, 6]);
    // a second exporter under the same, still running tracker keeps its ids
    let dir2 = tempfile::tempdir().unwrap();
    let mut e = Exporter::open(dir2.path(), options()).unwrap();
    for f in 0..50 {
        e.push(&batch(f), 9).unwrap();
    }
    drop(e);
    let mut e = Exporter::open(dir2.path(), options()).unwrap();
    for f in 50..100 {
        e.push(&batch(f), 9).unwrap();
    }
    e.push(&end(), 9).unwrap();
    assert_eq!(e.stats().id_offsets, 0);
}

#[test]
fn live_hours_are_named_by_utc_date_and_the_journal_stays_small() {
    use vibe_edge::wire::FLAG_LIVE;
    let dir = tempfile::tempdir().unwrap();
    let options = ExportOptions {
        trajectories: true,
        mot: false,
        mot_detections: false,
        fsync_interval: Duration::from_secs(3600),
        budget: Default::default(),
    };
    let mut e = Exporter::open(dir.path(), options).unwrap();
    // 2026-12-12T09:59:00Z, one batch a minute for three hours
    let start_ns: u64 = (20_799 * 86_400 + 9 * 3600 + 59 * 60) * 1_000_000_000;
    for f in 0..180u64 {
        let mut b = batch(f);
        b.header.flags = FLAG_LIVE;
        b.header.timestamp_ns = start_ns + f * 60_000_000_000;
        for i in 0..b.len as usize {
            b.items[i].timestamp_ns = b.header.timestamp_ns;
        }
        e.push(&b, 7).unwrap();
    }
    // within an hour nothing is acknowledged before the interval; completed hours are
    assert!(e.acked_rows() > 0 && e.stats().pending_rows > 0);
    let names: Vec<String> = outputs(dir.path()).into_iter().map(|(n, _)| n).collect();
    assert_eq!(
        names,
        ["trajectories-20261212T09.csv", "trajectories-20261212T10.csv", "trajectories-20261212T11.csv"],
        "completed hours"
    );
    let journal = std::fs::read_to_string(dir.path().join(JOURNAL)).unwrap();
    assert_eq!(journal.lines().count(), 1, "rewritten to one record when an hour completes: {journal}");
    e.push(&TrackBatch { header: BatchHeader::end(0, 0, FLAG_LIVE, 0), ..Default::default() }, 7).unwrap();
    let names: Vec<String> = outputs(dir.path()).into_iter().map(|(n, _)| n).collect();
    assert_eq!(names.len(), 4);
    assert_eq!(names[3], "trajectories-20261212T12.csv");
    let rows: usize = names.iter().map(|n| read_trajectories(&dir.path().join(n)).unwrap().rows.len()).sum();
    assert_eq!(rows, 180 * 3);
    assert!(read_watermark(dir.path()).unwrap().done);
}

#[test]
fn detections_file_and_held_headings() {
    use vibe_shared::{BBox, RoadUserClass};
    let dir = tempfile::tempdir().unwrap();
    let options = ExportOptions {
        trajectories: true,
        mot: false,
        mot_detections: true,
        fsync_interval: Duration::ZERO,
        budget: Default::default(),
    };
    let mut e = Exporter::open(dir.path(), options).unwrap();
    // one track: standing (frames 0, 1), north-east at 1.4 m/s (2..6), standing with slow
    // jitter (6..10), then west
    let velocity = |f: u64| match f {
        0..2 => [0.1, 0.0],
        2..6 => [1.0, 1.0],
        6..10 => [0.0, 0.1],
        _ => [-1.0, 0.0],
    };
    for f in 0..12u64 {
        let mut b = TrackBatch {
            header: BatchHeader { frame: f, timestamp_ns: f * 100_000_000, stream: STREAM, ..Default::default() },
            ..Default::default()
        };
        b.push(TrackMsg {
            id: 1,
            class: 3,
            bbox: [f as f32, 0.0, 20.0, 50.0],
            ground: [f as f32 * 0.1, 0.0],
            velocity: velocity(f),
            frame: f,
            timestamp_ns: b.header.timestamp_ns,
            ..Default::default()
        });
        let mut d = DetectionBatch::default();
        d.clear(BatchHeader { frame: f, timestamp_ns: b.header.timestamp_ns, stream: STREAM, ..Default::default() });
        for k in 0..2 {
            d.push(DetectionMsg::new(
                BBox::new(f as f64, 60.0 * k as f64, 20.0, 50.0),
                0.5,
                Some(RoadUserClass::Pedestrian),
            ));
        }
        // frame 3's detections were lost on the way; frame 4's belong to another frame
        let dets = match f {
            3 => None,
            4 => Some(DetectionBatch { header: BatchHeader { frame: 40, ..d.header }, ..d }),
            _ => Some(d),
        };
        e.push_with_detections(&b, dets.as_ref(), ORIGIN).unwrap();
    }
    e.push(&end(), ORIGIN).unwrap();
    assert_eq!(e.stats().missing_detections, 2);
    assert_eq!(e.stats().detection_rows, 20);
    let files = outputs(dir.path());
    let det = files.iter().find(|(n, _)| n.starts_with("detections-")).expect("a detections file");
    let rows = read_mot(&dir.path().join(&det.0), MotKind::Detections).unwrap();
    assert_eq!(rows.len(), 20);
    assert!(rows.iter().all(|r| r.frame != 4 && r.frame != 5 && r.id == -1 && r.score == 0.5));
    assert!(rows.iter().all(|r| r.class() == Some(RoadUserClass::Pedestrian)));
    let csv = files.iter().find(|(n, _)| n.ends_with(".csv")).unwrap();
    let t = read_trajectories(&dir.path().join(&csv.0)).unwrap();
    let psi: Vec<f64> = t.points().map(|p| p.psi_rad).collect();
    use std::f64::consts::{FRAC_PI_4, PI};
    assert_eq!(psi.len(), 12);
    assert!(psi[..2].iter().all(|p| *p == 0.0), "no heading known yet: {psi:?}");
    assert!(psi[2..10].iter().all(|p| (p - FRAC_PI_4).abs() < 1e-3), "north-east, held while standing: {psi:?}");
    assert!(psi[10..].iter().all(|p| (p - PI).abs() < 1e-3), "{psi:?}");
}
