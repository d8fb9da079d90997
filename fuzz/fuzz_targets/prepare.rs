//! Fuzz a whole `vibe-train prepare` run below the command line: any trajectory file is either
//! refused with an error or prepared without a panic, and every split it writes reads back.
#![no_main]

use vibe_shared::formats::trajectory::read_trajectories_or_empty;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(dir) = tempfile::tempdir() else { return };
    let input = dir.path().join("tracks.csv");
    if std::fs::write(&input, data).is_err() {
        return;
    }
    let out = dir.path().join("prepared");
    let cfg = vibe_trainer::prepare::PrepareConfig::default();
    if vibe_trainer::prepare::run(&[input], None, &out, &cfg).is_ok() {
        for split in ["train.csv", "validation.csv", "test.csv"] {
            let path = out.join(split);
            if path.exists() {
                read_trajectories_or_empty(&path).expect("a split prepare wrote must read back");
            }
        }
    }
});
