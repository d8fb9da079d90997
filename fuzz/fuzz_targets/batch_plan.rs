//! Fuzz the nightly batch's plan parser: any text is a plan or an error naming the plan file;
//! never a panic. (Its files are checked too: a relative path resolves inside an empty folder.)
#![no_main]

use vibe_trainer::batch::plan::Plan;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(dir) = tempfile::tempdir() else { return };
    if let Err(e) = Plan::parse(text, &dir.path().join("nightly.toml")) {
        assert!(e.to_string().contains("nightly.toml"), "{e}");
    }
});
