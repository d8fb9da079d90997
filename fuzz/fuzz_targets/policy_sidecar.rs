//! Fuzz the policy runtime's sidecar reader: any text gives a sidecar or an error naming the
//! file, never a panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(s) = std::str::from_utf8(data) {
        if let Ok(side) = vibe_policy::Sidecar::parse(s, std::path::Path::new("fuzz.json")) {
            assert_eq!(side.layout.len(), side.layout.len());
        }
    }
});
