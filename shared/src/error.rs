//! One error type for every reader: it names the file, the line and the field.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in an input a problem was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// The file (or a name such as `<memory>` for text parsed from a string).
    pub file: PathBuf,
    /// 1-based line number, when the problem is on one line.
    pub line: Option<usize>,
    /// The column or key, when the problem is in one field.
    pub field: Option<String>,
}

/// A malformed or unreadable input. Displayed as one line a person can act on:
/// `det.txt:12: field `w`: negative size -3`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct FormatError {
    pub location: Location,
    pub message: String,
}

impl FormatError {
    /// An error about the whole file (unreadable, empty, ...).
    pub fn file(file: &Path, message: impl Into<String>) -> Self {
        Self { location: Location { file: file.to_path_buf(), line: None, field: None }, message: message.into() }
    }

    /// An error on one line.
    pub fn line(file: &Path, line: usize, message: impl Into<String>) -> Self {
        Self { location: Location { file: file.to_path_buf(), line: Some(line), field: None }, message: message.into() }
    }

    /// An error in one field of one line.
    pub fn field(file: &Path, line: usize, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            location: Location { file: file.to_path_buf(), line: Some(line), field: Some(field.into()) },
            message: message.into(),
        }
    }

    /// An error in a named field without a known line (e.g. a derived check on a whole file).
    pub fn key(file: &Path, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            location: Location { file: file.to_path_buf(), line: None, field: Some(field.into()) },
            message: message.into(),
        }
    }

    /// Reading the file itself failed.
    pub fn io(file: &Path, err: &std::io::Error) -> Self {
        Self::file(file, format!("cannot read: {err}"))
    }
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.location.file.display())?;
        if let Some(line) = self.location.line {
            write!(f, ":{line}")?;
        }
        if let Some(field) = &self.location.field {
            write!(f, ": field `{field}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

/// Result of a reader.
pub type Result<T> = std::result::Result<T, FormatError>;

/// Parse one finite `f64` field, with an error that names the field.
pub fn parse_finite(file: &Path, line: usize, field: &str, text: &str) -> Result<f64> {
    let t = text.trim();
    let v: f64 = t.parse().map_err(|_| FormatError::field(file, line, field, format!("not a number: {t:?}")))?;
    if !v.is_finite() {
        return Err(FormatError::field(file, line, field, format!("not finite: {t}")));
    }
    Ok(v)
}

/// Parse one integer field, with an error that names the field.
pub fn parse_int(file: &Path, line: usize, field: &str, text: &str) -> Result<i64> {
    let t = text.trim();
    if let Ok(v) = t.parse::<i64>() {
        return Ok(v);
    }
    // MOTChallenge files often write integers as `1.000000`; accept exact integers only.
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() && v.fract() == 0.0 && v.abs() < 9.0e15 => Ok(v as i64),
        _ => Err(FormatError::field(file, line, field, format!("not an integer: {t:?}"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_names_file_line_and_field() {
        let e = FormatError::field(Path::new("det.txt"), 12, "w", "negative size -3");
        assert_eq!(e.to_string(), "det.txt:12: field `w`: negative size -3");
        let e = FormatError::file(Path::new("a.csv"), "empty file");
        assert_eq!(e.to_string(), "a.csv: empty file");
    }

    #[test]
    fn numbers_are_checked() {
        let p = Path::new("x");
        assert!(parse_finite(p, 1, "a", "NaN").is_err());
        assert!(parse_finite(p, 1, "a", "inf").is_err());
        assert!(parse_finite(p, 1, "a", "abc").is_err());
        assert_eq!(parse_finite(p, 1, "a", " 2.5 ").unwrap(), 2.5);
        assert_eq!(parse_int(p, 1, "a", "3.000").unwrap(), 3);
        assert!(parse_int(p, 1, "a", "3.5").is_err());
        assert!(parse_int(p, 1, "a", "nan").is_err());
    }
}
