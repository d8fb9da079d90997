//! Small file facts every binary needs: a file's SHA-256, its (length, modification time) stamp,
//! and an exclusive hold on a folder (`flock` on a lock file in it). One implementation for the
//! edge's exporter and shipper and the trainer's batch.

use std::fs::OpenOptions;
use std::io::Read;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

/// Lower-case hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Size and SHA-256 (lower-case hex) of a file's bytes.
pub fn sha256_file(path: &Path) -> std::io::Result<(u64, String)> {
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut n = 0u64;
    loop {
        let k = f.read(&mut buf)?;
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
        n += k as u64;
    }
    Ok((n, hex(&h.finalize())))
}

/// A file's length and modification time (ns since the epoch; 0 where the file system gives none):
/// what tells that a file changed without reading it.
pub fn stamp(path: &Path) -> std::io::Result<(u64, u128)> {
    let m = std::fs::metadata(path)?;
    let t = m.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok()).map_or(0, |d| d.as_nanos());
    Ok((m.len(), t))
}

/// Why a folder could not be held.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another process holds it; `holder` is the pid it wrote ("unknown" if none).
    #[error("{} is in use by another {who} (pid {holder})", dir.display())]
    Busy { dir: PathBuf, who: String, holder: String },
    /// The folder or its lock file could not be made, opened, locked or written.
    #[error("{}: cannot {what}: {source}", dir.display())]
    Io { dir: PathBuf, what: &'static str, source: std::io::Error },
}

/// An exclusive hold on a folder: `flock(LOCK_EX)` on a lock file in it, which holds the holder's
/// pid. The kernel releases it when the process ends, however it ends (`kill -9` included), so
/// a crash never leaves a stale lock.
#[derive(Debug)]
pub struct FolderLock {
    _file: std::fs::File,
}

impl FolderLock {
    /// Take `dir` (creating it) through its lock file `file_name`, or fail at once; `who` names
    /// the kind of holder in the error.
    pub fn acquire(dir: &Path, file_name: &str, who: &str) -> Result<Self, LockError> {
        use std::io::{Seek as _, Write as _};
        use std::os::fd::AsRawFd;
        let io = |what: &'static str| move |source| LockError::Io { dir: dir.to_path_buf(), what, source };
        std::fs::create_dir_all(dir).map_err(io("create it"))?;
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(dir.join(file_name))
            .map_err(io("open its lock file"))?;
        // SAFETY: flock on a file descriptor this function owns; no memory is shared.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc != 0 {
            let err = std::io::Error::last_os_error();
            if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                return Err(LockError::Busy {
                    dir: dir.to_path_buf(),
                    who: who.to_owned(),
                    holder: if holder.is_empty() { "unknown".into() } else { holder.to_owned() },
                });
            }
            return Err(io("lock its lock file")(err));
        }
        let pid = std::process::id();
        file.set_len(0)
            .and_then(|_| file.rewind())
            .and_then(|_| writeln!(file, "{pid}"))
            .and_then(|_| file.sync_all())
            .map_err(io("write its lock file"))?;
        Ok(Self { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digest_stamp_and_one_holder() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("a");
        std::fs::write(&f, "x").unwrap();
        assert_eq!(
            sha256_file(&f).unwrap(),
            (1, "2d711642b726b04401627ca9fbac32f5c8530fb1903cc4db02258717921a4881".into())
        );
        assert_eq!(stamp(&f).unwrap().0, 1);
        let held = FolderLock::acquire(d.path(), ".lock", "test").unwrap();
        let e = FolderLock::acquire(d.path(), ".lock", "test").unwrap_err();
        assert!(e.to_string().contains(&format!("in use by another test (pid {})", std::process::id())), "{e}");
        drop(held);
        FolderLock::acquire(d.path(), ".lock", "test").unwrap();
    }
}
