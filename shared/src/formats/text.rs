//! Whole-file text IO every reader and writer of this folder shares (TOML, GeoJSON, CSV, MOT,
//! OSM): reading with an error that names the file (and the line of the first byte that is not
//! UTF-8), writing through a temporary file renamed into place, the byte-order mark some Windows
//! editors write, and the 1-based line of a byte offset.

use crate::error::{FormatError, Result};
use std::path::Path;

/// Read a whole text file, with an error that names it; bytes that are not UTF-8 are an error
/// naming the line they are on.
pub(crate) fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| FormatError::io(path, &e))?;
    String::from_utf8(bytes).map_err(|e| {
        let offset = e.utf8_error().valid_up_to();
        FormatError::line(path, 1 + newlines(e.as_bytes().get(..offset).unwrap_or_default()), "not valid UTF-8")
    })
}

/// Write `text` to `path` safely ([`crate::output::write_atomic`]): a reader never sees a
/// half-written file, and a device, directory or FIFO at `path` is refused, not replaced.
pub(crate) fn write_text(path: &Path, text: &str) -> Result<()> {
    crate::output::write_atomic(path, text.as_bytes())
}

/// Text without a leading UTF-8 byte-order mark.
pub(crate) fn strip_bom(text: &str) -> &str {
    text.strip_prefix('\u{feff}').unwrap_or(text)
}

/// The 1-based line of byte `offset` in `text` (offsets past the end count as the last line).
pub(crate) fn line_at(text: &str, offset: usize) -> usize {
    1 + newlines(text.as_bytes().get(..offset.min(text.len())).unwrap_or_default())
}

fn newlines(bytes: &[u8]) -> usize {
    bytes.iter().filter(|&&c| c == b'\n').count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_byte_that_is_not_utf8_is_named_by_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.csv");
        std::fs::write(&path, b"a,b\n1,2\n3,\xff\n").unwrap();
        let e = read_text(&path).unwrap_err();
        assert_eq!((e.location.line, e.message.as_str()), (Some(3), "not valid UTF-8"), "{e}");
        assert!(read_text(&dir.path().join("missing.csv")).unwrap_err().to_string().contains("missing.csv"));
    }

    #[test]
    fn lines_and_marks() {
        assert_eq!((line_at("a\nb\nc", 0), line_at("a\nb\nc", 2), line_at("a\nb\nc", 99)), (1, 2, 3));
        assert_eq!((strip_bom("\u{feff}x"), strip_bom("x")), ("x", "x"));
    }
}
