//! The export folder's disk budget (`[export] max_disk_gb`, `min_free_gb`): a box runs for months
//! on a small disk, so its completed hour files must not fill it.
//!
//! - Only **completed** hour files are ever deleted (the open hour's `.partial` files, the journal
//!   and the lock are not): no acknowledged row of a kept file is lost, and the journal, which
//!   names only the open hour, stays consistent.
//! - A file is **shipped** when `vibe-edge ship` has copied and verified it and left the marker
//!   `<file>.shipped` beside it.
//! - **Over budget** (`max_disk_gb`: the completed files together exceed it): the oldest *shipped*
//!   files go first, until the folder is within budget; unshipped files never go for this reason.
//! - **Low space** (`min_free_gb`: the filesystem's free space is below it): the oldest shipped
//!   files go first, then — only while space is still short — the oldest *unshipped* ones (data
//!   that never reached the trainer is lost then, so each such deletion is logged as a warning).
//! - Oldest means earliest completed (modification time, then name). Every deletion is logged
//!   and counted by reason (`vibe_export_deleted_total{reason}`: `budget`, `low_space_shipped`,
//!   `low_space_unshipped`).

use std::path::{Path, PathBuf};

/// Suffix of the marker `vibe-edge ship` leaves beside a file it has delivered.
pub const SHIPPED: &str = ".shipped";

/// The limits (both off by default).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Budget {
    /// Most bytes the completed files may take together (`None`: no limit).
    pub max_bytes: Option<u64>,
    /// Least free bytes the filesystem must keep (`None`: no limit).
    pub min_free_bytes: Option<u64>,
}

impl Budget {
    /// From gigabytes (10⁹ bytes) as the configuration gives them; 0 turns a limit off.
    pub fn from_gb(max_disk_gb: f64, min_free_gb: f64) -> Self {
        let bytes = |gb: f64| (gb.is_finite() && gb > 0.0).then_some((gb * 1e9) as u64);
        Self { max_bytes: bytes(max_disk_gb), min_free_bytes: bytes(min_free_gb) }
    }

    /// Whether any limit is set.
    pub fn is_on(&self) -> bool {
        self.max_bytes.is_some() || self.min_free_bytes.is_some()
    }
}

/// Why a file was deleted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    /// Shipped, and the folder was over `max_disk_gb`.
    Budget,
    /// Shipped, and the filesystem was below `min_free_gb`.
    LowSpaceShipped,
    /// Not shipped, and the filesystem was still below `min_free_gb` with no shipped file left.
    LowSpaceUnshipped,
}

impl Reason {
    /// The label of `vibe_export_deleted_total`.
    pub fn label(self) -> &'static str {
        match self {
            Self::Budget => "budget",
            Self::LowSpaceShipped => "low_space_shipped",
            Self::LowSpaceUnshipped => "low_space_unshipped",
        }
    }
}

/// A completed hour file of the folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Completed {
    /// Its path.
    pub path: PathBuf,
    /// Its size, bytes.
    pub bytes: u64,
    /// Whether its `.shipped` marker is there.
    pub shipped: bool,
    /// When it was completed (modification time, ns since the epoch).
    pub completed_ns: u128,
}

/// Which files to delete, in order, and why: `files` oldest first (as [`completed_files`] gives
/// them), `free` the filesystem's free bytes now. Pure: the decision of [`enforce`].
pub fn plan(files: &[Completed], free: u64, budget: Budget) -> Vec<(usize, Reason)> {
    struct State {
        used: u64,
        free: u64,
        gone: Vec<bool>,
        out: Vec<(usize, Reason)>,
    }
    impl State {
        fn take(&mut self, i: usize, bytes: u64, why: Reason) {
            self.gone[i] = true;
            self.used = self.used.saturating_sub(bytes);
            self.free = self.free.saturating_add(bytes);
            self.out.push((i, why));
        }
    }
    let mut st =
        State { used: files.iter().map(|f| f.bytes).sum(), free, gone: vec![false; files.len()], out: Vec::new() };
    if let Some(max) = budget.max_bytes {
        for (i, f) in files.iter().enumerate() {
            if st.used <= max {
                break;
            }
            if f.shipped {
                st.take(i, f.bytes, Reason::Budget);
            }
        }
    }
    if let Some(min) = budget.min_free_bytes {
        for (shipped, why) in [(true, Reason::LowSpaceShipped), (false, Reason::LowSpaceUnshipped)] {
            for (i, f) in files.iter().enumerate() {
                if st.free >= min {
                    break;
                }
                if !st.gone[i] && f.shipped == shipped {
                    st.take(i, f.bytes, why);
                }
            }
        }
    }
    st.out
}

/// The folder's completed hour files (not `.partial`, not the journal, the lock or markers),
/// oldest first.
pub fn completed_files(dir: &Path) -> std::io::Result<Vec<Completed>> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let hourly = ["trajectories-", "tracks-", "detections-"].iter().any(|p| name.starts_with(p));
        if !hourly || name.ends_with(super::PARTIAL) || name.ends_with(SHIPPED) {
            continue;
        }
        let meta = entry.metadata()?;
        if !meta.is_file() {
            continue;
        }
        let completed_ns =
            meta.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok()).map_or(0, |d| d.as_nanos());
        let path = entry.path();
        let shipped = marker(&path).is_file();
        files.push(Completed { path, bytes: meta.len(), shipped, completed_ns });
    }
    files.sort_by(|a, b| a.completed_ns.cmp(&b.completed_ns).then_with(|| a.path.cmp(&b.path)));
    Ok(files)
}

/// The `.shipped` marker of a file.
pub fn marker(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(SHIPPED);
    PathBuf::from(s)
}

/// Free bytes of the filesystem holding `dir` (for an unprivileged process, as `df` shows).
pub fn free_bytes(dir: &Path) -> std::io::Result<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes())
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidInput, "a NUL in the path"))?;
    let mut st = std::mem::MaybeUninit::<libc::statvfs>::zeroed();
    // SAFETY: a valid C string and a pointer to writable statvfs memory.
    let rc = unsafe { libc::statvfs(c.as_ptr(), st.as_mut_ptr()) };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: statvfs succeeded and filled the struct.
    let st = unsafe { st.assume_init() };
    // fsblkcnt_t and c_ulong are 64 bits here but 32 on some targets
    #[allow(clippy::useless_conversion)]
    Ok(u64::from(st.f_bavail).saturating_mul(u64::from(st.f_frsize)))
}

/// One deletion.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Deleted {
    /// The file.
    pub path: PathBuf,
    /// Its size, bytes.
    pub bytes: u64,
    /// Why.
    pub reason: Reason,
}

/// Apply the budget to `dir` now: delete what [`plan`] says (and the deleted files' markers),
/// each deletion logged; returns them.
pub fn enforce(dir: &Path, budget: Budget) -> std::io::Result<Vec<Deleted>> {
    if !budget.is_on() {
        return Ok(Vec::new());
    }
    let files = completed_files(dir)?;
    let free = free_bytes(dir)?;
    let mut done = Vec::new();
    for (i, reason) in plan(&files, free, budget) {
        let f = &files[i];
        std::fs::remove_file(&f.path)?;
        let _ = std::fs::remove_file(marker(&f.path));
        match reason {
            Reason::LowSpaceUnshipped => tracing::warn!(
                file = %f.path.display(), bytes = f.bytes, reason = reason.label(),
                "deleted an export that was never shipped: the disk is below export.min_free_gb"
            ),
            _ => {
                tracing::info!(file = %f.path.display(), bytes = f.bytes, reason = reason.label(), "deleted a shipped export")
            }
        }
        done.push(Deleted { path: f.path.clone(), bytes: f.bytes, reason });
    }
    Ok(done)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(n: u128, bytes: u64, shipped: bool) -> Completed {
        Completed { path: PathBuf::from(format!("trajectories-h{n}.csv")), bytes, shipped, completed_ns: n }
    }

    #[test]
    fn over_budget_only_shipped_files_go_oldest_first() {
        let files = [f(1, 100, false), f(2, 100, true), f(3, 100, true), f(4, 100, false)];
        let b = Budget { max_bytes: Some(250), min_free_bytes: None };
        assert_eq!(plan(&files, 1_000_000, b), vec![(1, Reason::Budget), (2, Reason::Budget)]);
        // nothing shipped: nothing goes, however far over
        let unshipped = [f(1, 100, false), f(2, 100, false)];
        assert!(plan(&unshipped, 1_000_000, Budget { max_bytes: Some(0), min_free_bytes: None }).is_empty());
    }

    #[test]
    fn low_space_takes_shipped_first_then_the_oldest_unshipped() {
        let files = [f(1, 100, false), f(2, 100, true), f(3, 100, false), f(4, 100, true)];
        let b = Budget { max_bytes: None, min_free_bytes: Some(1000) };
        // 750 free: 250 short → both shipped (200), then the oldest unshipped
        assert_eq!(
            plan(&files, 750, b),
            vec![(1, Reason::LowSpaceShipped), (3, Reason::LowSpaceShipped), (0, Reason::LowSpaceUnshipped)]
        );
        assert!(plan(&files, 1000, b).is_empty(), "enough space: nothing goes");
        assert_eq!(plan(&files, 950, b), vec![(1, Reason::LowSpaceShipped)]);
    }

    #[test]
    fn both_limits_never_delete_a_file_twice() {
        let files = [f(1, 100, true), f(2, 100, true), f(3, 100, false)];
        let b = Budget { max_bytes: Some(150), min_free_bytes: Some(400) };
        assert_eq!(
            plan(&files, 100, b),
            vec![(0, Reason::Budget), (1, Reason::Budget), (2, Reason::LowSpaceUnshipped)]
        );
        assert_eq!(Budget::from_gb(0.0, 0.0), Budget::default());
        assert!(!Budget::from_gb(0.0, f64::NAN).is_on());
        assert_eq!(Budget::from_gb(2.5, 0.5).max_bytes, Some(2_500_000_000));
    }

    #[test]
    fn enforce_deletes_completed_files_and_their_markers_only() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        for (name, shipped) in [("trajectories-1-h0000.csv", true), ("trajectories-1-h0001.csv", false)] {
            std::fs::write(d.join(name), vec![b'x'; 1000]).unwrap();
            if shipped {
                std::fs::write(marker(&d.join(name)), b"").unwrap();
            }
        }
        std::fs::write(d.join("trajectories-1-h0002.csv.partial"), vec![b'x'; 1000]).unwrap();
        std::fs::write(d.join(super::super::JOURNAL), b"v2 ...\n").unwrap();
        let files = completed_files(d).unwrap();
        assert_eq!(files.len(), 2, "{files:?}");
        // every file is over a 1-byte budget, but only the shipped one may go
        let gone = enforce(d, Budget { max_bytes: Some(1), min_free_bytes: None }).unwrap();
        assert_eq!(gone.len(), 1);
        assert!(gone[0].path.ends_with("trajectories-1-h0000.csv") && gone[0].reason == Reason::Budget);
        assert!(!d.join("trajectories-1-h0000.csv").exists() && !marker(&d.join("trajectories-1-h0000.csv")).exists());
        assert!(d.join("trajectories-1-h0001.csv").exists() && d.join("trajectories-1-h0002.csv.partial").exists());
        assert!(d.join(super::super::JOURNAL).exists());
        assert!(free_bytes(d).unwrap() > 0);
    }
}
