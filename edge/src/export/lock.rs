//! One holder per export folder: `flock` on a lock file in it (the run's, the shipper's), through
//! [`vibe_shared::files::FolderLock`].

use std::path::Path;

/// An exclusive hold on an export folder for one `vibe-edge run`: `flock(LOCK_EX)` on
/// `<dir>/.vibe-edge.lock`, which holds the holder's pid. The kernel releases it when the process
/// ends, however it ends (`kill -9` included), so a crash never leaves a stale lock.
#[derive(Debug)]
pub struct ExportLock {
    _lock: vibe_shared::files::FolderLock,
}

impl ExportLock {
    /// The lock file's name inside the export folder.
    pub const FILE: &'static str = ".vibe-edge.lock";

    /// Takes the folder (creating it), or fails at once with a line that names the holder's pid.
    pub fn acquire(dir: &Path) -> anyhow::Result<Self> {
        Self::acquire_named(dir, Self::FILE, "vibe-edge run")
    }

    /// The same hold through another lock file of the folder, for another kind of holder (`who`
    /// names it in the error), e.g. the shipper's `.vibe-ship.lock`.
    pub fn acquire_named(dir: &Path, file_name: &str, who: &str) -> anyhow::Result<Self> {
        use vibe_shared::files::{FolderLock, LockError};
        match FolderLock::acquire(dir, file_name, who) {
            Ok(lock) => Ok(ExportLock { _lock: lock }),
            Err(e @ LockError::Busy { .. }) => {
                anyhow::bail!("export folder {e}; stop it or set export.dir to another folder")
            }
            Err(e) => anyhow::bail!("export folder {e}"),
        }
    }
}
