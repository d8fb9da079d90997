//! Fuzz the landmarks CSV reader, both forms: any text must give landmarks or an error, never a
//! panic.
#![no_main]

use std::path::Path;
use vibe_shared::formats::landmarks::{parse_landmarks, parse_landmarks_satellite, SatelliteFrame};

const FRAME: SatelliteFrame = SatelliteFrame { metres_per_pixel: 0.1, origin_px: (512.0, 512.0), rotation_rad: 0.3 };

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(s) = std::str::from_utf8(data) {
        let _ = parse_landmarks(s, Path::new("fuzz"));
        let _ = parse_landmarks_satellite(s, Path::new("fuzz"), &FRAME);
    }
});
