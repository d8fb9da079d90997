//! Fuzz the TOML configuration loader: any input must give a value or an error, never a panic.
//!
//! This crate has no serde dependency of its own, so the target parses into small
//! `deny_unknown_fields` structs that vibe-shared already defines (a calibration report has
//! strings, options, floats, booleans and an array of tables; a pose has fixed-size arrays).
#![no_main]

use std::path::Path;
use vibe_shared::formats::camera::{CalibrationReport, Pose};
use vibe_shared::formats::config::{check_finite, line_of_key, parse_toml};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(s) = std::str::from_utf8(data) {
        let source = Path::new("fuzz");
        if let Ok(report) = parse_toml::<CalibrationReport>(s, source) {
            let _ = check_finite(source, "rms_px", report.rms_px);
        }
        let _ = parse_toml::<Pose>(s, source);
        let _ = line_of_key(s, "landmarks[1].residual_px");
        if let Some(key) = s.lines().next() {
            let _ = line_of_key(s, key);
        }
    }
});
