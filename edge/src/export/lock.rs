//! One holder per export folder: `flock` on a lock file in it (the run's, the shipper's).

use std::fs::OpenOptions;
use std::path::Path;

/// An exclusive hold on an export folder for one `vibe-edge run`: `flock(LOCK_EX)` on
/// `<dir>/.vibe-edge.lock`, which holds the holder's pid. The kernel releases it when the process
/// ends, however it ends (`kill -9` included), so a crash never leaves a stale lock.
#[derive(Debug)]
pub struct ExportLock {
    _file: std::fs::File,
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
        use std::io::{Read as _, Seek as _, Write as _};
        use std::os::fd::AsRawFd;
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("export folder {}: cannot create it: {e}", dir.display()))?;
        let path = dir.join(file_name);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| anyhow::anyhow!("export folder {}: cannot open its lock file: {e}", dir.display()))?;
        // SAFETY: flock on a file descriptor this function owns; no memory is shared.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc != 0 {
            let err = std::io::Error::last_os_error();
            if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                anyhow::bail!(
                    "export folder {} is in use by another {who} (pid {}); stop it or set export.dir to another folder",
                    dir.display(),
                    if holder.is_empty() { "unknown" } else { holder }
                );
            }
            anyhow::bail!("export folder {}: cannot lock {}: {err}", dir.display(), path.display());
        }
        let pid = std::process::id();
        let written = file.set_len(0).and_then(|_| file.rewind()).and_then(|_| writeln!(file, "{pid}"));
        if let Err(e) = written.and_then(|_| file.sync_all()) {
            anyhow::bail!("export folder {}: cannot write the lock file: {e}", dir.display());
        }
        Ok(ExportLock { _file: file })
    }
}
