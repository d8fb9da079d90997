//! Fuzz a whole `vibe-edge track` run below the command line: any detection text is either refused
//! by the reader or tracked by every tracker (ViBe, SORT, IOU) without a panic or a hang, and the
//! tracks it writes read back.
#![no_main]

use vibe_edge::track::run::{detections_by_frame, drop_repeated_rows, track_image_space, RunOptions, TrackerKind};
use vibe_shared::formats::mot::{format_mot, parse_mot_rows, MotKind, MotRow};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let source = std::path::Path::new("fuzz");
    let Ok(mut rows) = parse_mot_rows(text, source, MotKind::Detections) else { return };
    drop_repeated_rows(&mut rows);
    let detections = detections_by_frame(&rows);
    for kind in [TrackerKind::ViBe, TrackerKind::Sort, TrackerKind::Iou] {
        let options = RunOptions { kind, interpolate_s: 0.3, ..RunOptions::default() };
        let tracks = track_image_space(&detections, &options, |_, _| {});
        let out: Vec<MotRow> = tracks.iter().map(MotRow::from_track).collect();
        let written = format_mot(&out);
        let back = parse_mot_rows(&written, source, MotKind::Tracks).expect("written tracks must read back");
        assert_eq!(back.len(), out.len());
    }
});
