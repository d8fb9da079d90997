//! Fuzz the Lanelet2 OSM importer: any input must give a scene or an error, never a panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(s) = std::str::from_utf8(data) {
        let options = vibe_shared::formats::lanelet2::ImportOptions::default();
        if let Ok(got) = vibe_shared::formats::lanelet2::parse_lanelet2(s, std::path::Path::new("fuzz.osm"), &options) {
            // whatever the importer accepts must write as a scene GeoJSON
            vibe_shared::formats::scene::format_scene(&got.scene).expect("imported scene must be writable");
            let _ = got.report.summary();
        }
    }
});
