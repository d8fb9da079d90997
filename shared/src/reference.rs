//! Where the project's read-only reference data lives (`../shared/` beside the checkout: real
//! MOT15 sequences, videos, detectors). Commands look there for a default (the detector models,
//! the sample video); tests find their data through `testdata` (feature `test-support`).

use std::path::PathBuf;

/// The `shared/` folder: `$VIBE_SHARED_DIR` if set (cargo sets it from .cargo/config.toml),
/// else `../shared` beside the workspace root.
pub fn shared_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("VIBE_SHARED_DIR") {
        return PathBuf::from(dir);
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join("..").join("shared")
}
