//! Fuzz the trajectory CSV reader: any text must give a table or an error, never a panic.
#![no_main]

use std::path::Path;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(s) = std::str::from_utf8(data) {
        let _ = vibe_shared::formats::trajectory::parse_trajectories(s, Path::new("fuzz"));
    }
});
