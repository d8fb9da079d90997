//! Output files that are never torn, never clobber what they should not, and never panic.
//!
//! Every command writes its results through [`OutputFile`] (or [`write_atomic`]): the bytes go to
//! a fresh temporary file in the target's folder, are flushed and fsynced, and only then renamed
//! over the target, so a reader sees the old file or the whole new one, and a failed write (a full
//! disk, a file-size limit, an error half-way) leaves the previous file untouched. A target that
//! is not a regular file (a device such as `/dev/null` or `/dev/full`, a directory, a FIFO, a
//! socket) is refused before anything is written; a symbolic link is followed, so the file it
//! points at is replaced and the link stays. [`refuse_inputs`] refuses an output that is one of
//! the command's inputs. [`Stdout`] writes a command's printed output without panicking when
//! standard output is closed or full.

use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{FormatError, Result};

/// Where an output really goes: `path` itself, or the file a symbolic link points at. Refuses
/// anything that exists and is not a regular file, dangling links and paths without a folder.
pub fn resolve_target(path: &Path) -> Result<PathBuf> {
    if path.as_os_str().is_empty() {
        return Err(FormatError::file(path, "empty output path"));
    }
    let target = match fs::symlink_metadata(path) {
        Ok(meta) if meta.file_type().is_symlink() => fs::canonicalize(path).map_err(|e| {
            FormatError::file(path, format!("is a symbolic link that cannot be followed ({e}); not replaced"))
        })?,
        Ok(_) => path.to_path_buf(),
        Err(e) if e.kind() == io::ErrorKind::NotFound => path.to_path_buf(),
        Err(e) => return Err(FormatError::file(path, format!("cannot inspect: {e}"))),
    };
    match fs::metadata(&target) {
        Ok(meta) if meta.is_file() => {}
        Ok(meta) => {
            return Err(FormatError::file(
                path,
                format!("is {}, not a regular file; refusing to replace it (choose a file path)", kind(&meta)),
            ))
        }
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(FormatError::file(path, format!("cannot inspect: {e}"))),
    }
    let folder = parent_of(&target);
    match fs::metadata(&folder) {
        Ok(meta) if meta.is_dir() => Ok(target),
        Ok(_) => Err(FormatError::file(path, format!("cannot write: {} is not a folder", folder.display()))),
        Err(e) => Err(FormatError::file(path, format!("cannot write: folder {}: {e}", folder.display()))),
    }
}

fn parent_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

fn kind(meta: &fs::Metadata) -> &'static str {
    let t = meta.file_type();
    if t.is_dir() {
        return "a directory";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    "not a regular file"
}

/// Checks before any work is done that `out` can be written ([`resolve_target`]) and is none of
/// `inputs` ([`refuse_inputs`]), so a long run does not end in an error it could have told at once.
pub fn check_output(out: &Path, inputs: &[&Path]) -> Result<()> {
    resolve_target(out)?;
    refuse_inputs(out, inputs)
}

/// Refuses `out` when it names the same file as one of `inputs` (compared by device and inode,
/// so `./a.txt`, `a.txt` and a link to it are the same file): writing it would destroy the input.
pub fn refuse_inputs(out: &Path, inputs: &[&Path]) -> Result<()> {
    let Ok(out_meta) = fs::metadata(out) else { return Ok(()) };
    for input in inputs {
        if let Ok(in_meta) = fs::metadata(input) {
            if same_file(&out_meta, &in_meta) {
                return Err(FormatError::file(
                    out,
                    format!("is also an input ({}); refusing to overwrite it, choose another output", input.display()),
                ));
            }
        }
    }
    Ok(())
}

/// Refuses a list of inputs that names one file twice (`a.csv ./a.csv`): its rows would count
/// twice.
pub fn refuse_duplicate_inputs(inputs: &[&Path]) -> Result<()> {
    let metas: Vec<Option<fs::Metadata>> = inputs.iter().map(|p| fs::metadata(p).ok()).collect();
    for (i, a) in metas.iter().enumerate() {
        for (j, b) in metas.iter().enumerate().skip(i + 1) {
            if let (Some(a), Some(b)) = (a, b) {
                if same_file(a, b) {
                    return Err(FormatError::file(
                        inputs[j],
                        format!("is given twice (also as {}); its rows would count twice", inputs[i].display()),
                    ));
                }
            }
        }
    }
    Ok(())
}

#[cfg(unix)]
fn same_file(a: &fs::Metadata, b: &fs::Metadata) -> bool {
    use std::os::unix::fs::MetadataExt;
    a.dev() == b.dev() && a.ino() == b.ino()
}

#[cfg(not(unix))]
fn same_file(_: &fs::Metadata, _: &fs::Metadata) -> bool {
    false
}

/// A fresh temporary file beside `path`'s target (the file a link points at), named
/// `.<name>.<random><suffix>`; [`install`] puts it in place.
fn stage(path: &Path, suffix: &str) -> Result<(PathBuf, tempfile::NamedTempFile)> {
    let target = resolve_target(path)?;
    let folder = parent_of(&target);
    let name = target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp =
        tempfile::Builder::new().prefix(&format!(".{name}.")).suffix(suffix).tempfile_in(&folder).map_err(|e| {
            FormatError::file(path, format!("cannot create a temporary file in {}: {e}", folder.display()))
        })?;
    Ok((target, tmp))
}

/// Fsyncs the staged file, gives it the replaced file's permissions (else 0644), renames it over
/// `target` and fsyncs the folder, so the rename survives a power cut. Errors name `path`.
fn install(path: &Path, target: &Path, tmp: tempfile::NamedTempFile) -> Result<()> {
    let err = |what: &str, e: io::Error| FormatError::file(path, format!("cannot write ({what}): {e}"));
    tmp.as_file().sync_all().map_err(|e| err("fsync", e))?;
    if let Some(permissions) = fs::metadata(target).ok().map(|m| m.permissions()).or_else(default_permissions) {
        let _ = fs::set_permissions(tmp.path(), permissions);
    }
    tmp.persist(target).map_err(|e| err("rename", e.error))?;
    if let Ok(dir) = File::open(parent_of(target)) {
        let _ = dir.sync_all();
    }
    Ok(())
}

#[cfg(unix)]
fn default_permissions() -> Option<fs::Permissions> {
    use std::os::unix::fs::PermissionsExt;
    Some(fs::Permissions::from_mode(0o644))
}

#[cfg(not(unix))]
fn default_permissions() -> Option<fs::Permissions> {
    None
}

/// An output file being written: a temporary file beside the target until [`OutputFile::commit`]
/// renames it into place. Dropped without a commit (an error on the way), it is removed and the
/// target is untouched.
pub struct OutputFile {
    path: PathBuf,
    target: PathBuf,
    writer: BufWriter<tempfile::NamedTempFile>,
}

impl OutputFile {
    /// Starts writing `path` (see [`resolve_target`] for what is refused).
    pub fn create(path: &Path) -> Result<Self> {
        let (target, tmp) = stage(path, ".tmp")?;
        Ok(OutputFile { path: path.to_path_buf(), target, writer: BufWriter::with_capacity(64 * 1024, tmp) })
    }

    /// Flushes the file and puts it in place (`install`).
    pub fn commit(self) -> Result<()> {
        let tmp = self
            .writer
            .into_inner()
            .map_err(|e| FormatError::file(&self.path, format!("cannot write (flush): {}", e.into_error())))?;
        install(&self.path, &self.target, tmp)
    }
}

impl Write for OutputFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.writer.write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.writer.flush()
    }
}

/// For writers that insist on a path of their own (an image encoder that picks the format from
/// the extension): `write` fills a temporary path beside `path` with the same extension, which is
/// then put in place as [`OutputFile::commit`] does; on an error of `write` (or of the rename)
/// `path` is left as it was and the temporary file removed.
pub fn write_via_path<E: std::fmt::Display>(
    path: &Path,
    write: impl FnOnce(&Path) -> std::result::Result<(), E>,
) -> Result<()> {
    let suffix = path.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
    let (target, tmp) = stage(path, &suffix)?;
    write(tmp.path()).map_err(|e| FormatError::file(path, format!("cannot write: {e}")))?;
    // the writer may have replaced the file at the path: fsync what is there now
    let written = tempfile::NamedTempFile::from_parts(
        File::open(tmp.path()).map_err(|e| FormatError::file(path, format!("cannot write: {e}")))?,
        tmp.into_temp_path(),
    );
    install(path, &target, written)
}

/// Writes `bytes` to `path` through an [`OutputFile`]: all or nothing.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut out = OutputFile::create(path)?;
    out.write_all(bytes).map_err(|e| FormatError::file(path, format!("cannot write: {e}")))?;
    out.commit()
}

/// Why printing to standard output failed.
#[derive(Debug, thiserror::Error)]
pub enum StdoutError {
    /// The reader went away (`| head`): not an error for the user; exit quietly.
    #[error("standard output was closed")]
    Closed,
    /// Anything else (`> /dev/full`): one line for the user.
    #[error("cannot write to standard output: {0}")]
    Failed(io::Error),
}

impl From<io::Error> for StdoutError {
    fn from(e: io::Error) -> Self {
        if e.kind() == io::ErrorKind::BrokenPipe {
            StdoutError::Closed
        } else {
            StdoutError::Failed(e)
        }
    }
}

/// Standard output for a command's results: every write is checked and flushed at the end, so a
/// closed pipe or a full device becomes a [`StdoutError`], never a panic.
pub struct Stdout;

impl Stdout {
    /// Prints `text` and a newline, and flushes.
    pub fn line(text: impl AsRef<str>) -> std::result::Result<(), StdoutError> {
        Self::write(&[text.as_ref().as_bytes(), b"\n"])
    }

    /// Prints `text` as it is (no newline added), and flushes.
    pub fn text(text: impl AsRef<str>) -> std::result::Result<(), StdoutError> {
        Self::write(&[text.as_ref().as_bytes()])
    }

    fn write(parts: &[&[u8]]) -> std::result::Result<(), StdoutError> {
        let mut out = io::stdout().lock();
        for part in parts {
            out.write_all(part)?;
        }
        out.flush()?;
        Ok(())
    }
}

/// `out!("…", args)`: prints to standard output through [`Stdout::text`] and returns its
/// `Result` (use `?`), where `print!` would panic on a closed or full stdout.
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::output::Stdout::text(format!($($arg)*))
    };
}

/// `outln!("…", args)`: prints one line to standard output through [`Stdout::line`] and returns
/// its `Result` (use `?`), where `println!` would panic on a closed or full stdout.
#[macro_export]
macro_rules! outln {
    () => {
        $crate::output::Stdout::line("")
    };
    ($($arg:tt)*) => {
        $crate::output::Stdout::line(format!($($arg)*))
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_whole_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.txt");
        write_atomic(&path, b"one\n").unwrap();
        write_atomic(&path, b"two\n").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"two\n");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1, "a temporary file was left behind");
    }

    #[test]
    fn a_write_abandoned_half_way_leaves_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.txt");
        fs::write(&path, "old and whole\n").unwrap();
        {
            let mut out = OutputFile::create(&path).unwrap();
            out.write_all(b"new but tor").unwrap();
            // dropped: an error on the way
        }
        assert_eq!(fs::read_to_string(&path).unwrap(), "old and whole\n");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn refuses_directories_and_devices() {
        let dir = tempfile::tempdir().unwrap();
        let e = write_atomic(dir.path(), b"x").unwrap_err().to_string();
        assert!(e.contains("is a directory, not a regular file; refusing"), "{e}");
        // resolve_target alone (no write is attempted): a regression must not destroy a device
        #[cfg(unix)]
        for dev in ["/dev/null", "/dev/full"] {
            if Path::new(dev).exists() {
                let e = resolve_target(Path::new(dev)).unwrap_err().to_string();
                assert!(e.contains("is a character device, not a regular file"), "{e}");
            }
        }
    }

    #[cfg(unix)]
    #[test]
    fn follows_a_symbolic_link_and_keeps_it() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("real.txt");
        let link = dir.path().join("link.txt");
        fs::write(&real, "old").unwrap();
        std::os::unix::fs::symlink(&real, &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert!(fs::symlink_metadata(&link).unwrap().file_type().is_symlink(), "the link was replaced");
        assert_eq!(fs::read_to_string(&real).unwrap(), "new");
        let dangling = dir.path().join("dangling.txt");
        std::os::unix::fs::symlink(dir.path().join("nowhere/x"), &dangling).unwrap();
        let e = write_atomic(&dangling, b"x").unwrap_err().to_string();
        assert!(e.contains("symbolic link that cannot be followed"), "{e}");
    }

    #[test]
    fn a_path_writer_that_fails_leaves_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plot.png");
        fs::write(&path, "old").unwrap();
        let e = write_via_path(&path, |tmp| {
            assert_eq!(tmp.extension().unwrap(), "png");
            fs::write(tmp, "half")?;
            Err(io::Error::other("encoder failed"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("encoder failed"), "{e}");
        assert_eq!(fs::read_to_string(&path).unwrap(), "old");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
        write_via_path(&path, |tmp| fs::write(tmp, "new")).unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), "new");
    }

    #[test]
    fn refuses_an_output_that_is_an_input() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("det.txt");
        fs::write(&input, "1").unwrap();
        let same = dir.path().join(".").join("det.txt");
        let e = refuse_inputs(&same, &[&input]).unwrap_err().to_string();
        assert!(e.contains("is also an input"), "{e}");
        assert!(refuse_inputs(&dir.path().join("other.txt"), &[&input]).is_ok());
        let e = refuse_duplicate_inputs(&[&input, &dir.path().join("other.txt"), &same]).unwrap_err().to_string();
        assert!(e.contains("is given twice"), "{e}");
    }

    #[test]
    fn missing_folder_is_one_clear_line() {
        let e = write_atomic(Path::new("/nonexistent-folder/x.txt"), b"x").unwrap_err().to_string();
        assert!(e.starts_with("/nonexistent-folder/x.txt: cannot write: folder /nonexistent-folder: "), "{e}");
    }
}
