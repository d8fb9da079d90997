//! Reference data for tests and benchmarks (feature `test-support`, or this crate's own tests):
//! the data lives in [`crate::reference::shared_dir`].
//!
//! Tests never copy that data into the repository. When it is absent a test prints that it was
//! skipped and passes, except under `CI=true`, where absent reference data is a failure.

use std::path::PathBuf;

pub use crate::reference::shared_dir;

/// Whether this run is CI (`CI=true`), where missing reference data must fail a test.
pub fn in_ci() -> bool {
    std::env::var("CI").map(|v| v == "true" || v == "1").unwrap_or(false)
}

/// The path of `relative` under the shared folder if it exists. If it does not: under CI this
/// panics (the test fails), elsewhere it prints a skip line naming the test and returns `None`.
pub fn require(relative: &str, test: &str) -> Option<PathBuf> {
    let path = shared_dir().join(relative);
    if path.exists() {
        return Some(path);
    }
    if in_ci() {
        panic!("{test}: reference data {} not found (CI=true requires ../shared/)", path.display());
    }
    eprintln!("skipped {test}: reference data {} not found", path.display());
    None
}
