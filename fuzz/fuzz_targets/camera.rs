//! Fuzz the camera TOML reader: any input must give a camera or an error, never a panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(s) = std::str::from_utf8(data) {
        if let Ok(camera) = vibe_shared::formats::camera::parse_camera(s, std::path::Path::new("fuzz")) {
            // whatever the reader accepts, the writer must accept and read back the same
            let text = vibe_shared::formats::camera::format_camera(&camera).expect("accepted camera must be writable");
            let back = vibe_shared::formats::camera::parse_camera(&text, std::path::Path::new("fuzz"))
                .expect("written camera must read back");
            assert_eq!(back, camera);
        }
    }
});
