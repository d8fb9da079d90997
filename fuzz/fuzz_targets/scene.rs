//! Fuzz the scene GeoJSON reader: any input must give a scene or an error, never a panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(s) = std::str::from_utf8(data) {
        if let Ok(scene) = vibe_shared::formats::scene::parse_scene(s, std::path::Path::new("fuzz")) {
            // whatever the reader accepts, the writer must accept and read back
            let text = vibe_shared::formats::scene::format_scene(&scene).expect("accepted scene must be writable");
            let back = vibe_shared::formats::scene::parse_scene(&text, std::path::Path::new("fuzz"))
                .expect("written scene must read back");
            assert_eq!(back.exits.len(), scene.exits.len());
            assert_eq!(back.road.len(), scene.road.len());
            let _ = scene.bounds();
        }
    }
});
