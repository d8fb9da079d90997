//! Fuzz the crops directory reader: any manifest, rows and pixel bytes must give a crop set or an
//! error, never a panic. The input is split at the first two 0xFF bytes (never in UTF-8) into the
//! manifest text, the rows text and the bytes every pixel file reads as.
#![no_main]

use std::path::Path;
use vibe_shared::formats::crops::{format_manifest, format_rows, parse_crops};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let mut parts = data.splitn(3, |b| *b == 0xFF);
    let (Some(m), Some(r)) = (parts.next(), parts.next()) else { return };
    let pixels = parts.next().unwrap_or_default();
    let (Ok(m), Ok(r)) = (std::str::from_utf8(m), std::str::from_utf8(r)) else { return };
    let dir = Path::new("fuzz");
    if let Ok(set) = parse_crops(dir, m, r, |_| Ok(pixels.to_vec())) {
        // whatever the reader accepts, the writer's text must read back the same
        let back = parse_crops(dir, &format_manifest(&set.manifest), &format_rows(&set.rows), |_| Ok(pixels.to_vec()))
            .expect("an accepted set must read back");
        assert_eq!(back, set);
    }
});
