//! Fuzz the MOTChallenge reader: any text must give rows or an error, never a panic.
#![no_main]

use std::path::Path;
use vibe_shared::formats::mot::{parse_mot, MotKind};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(s) = std::str::from_utf8(data) {
        let _ = parse_mot(s, Path::new("fuzz"), MotKind::Detections);
        let _ = parse_mot(s, Path::new("fuzz"), MotKind::Tracks);
    }
});
