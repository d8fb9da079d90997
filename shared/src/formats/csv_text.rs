//! The small helpers every CSV-like reader and writer of this folder shares (trajectories,
//! MOT text, landmarks, crops): whole-file text IO (from [`super::text`]), the CSV reader that knows each record's true
//! line, header checks, duplicate keys, number fields, field quoting; and the strategies their
//! property tests draw from.

use crate::error::{parse_finite, parse_int, FormatError, Result};
use std::collections::HashMap;
use std::fmt::{Display, Write as _};
use std::hash::Hash;
use std::path::Path;

pub(crate) use super::text::{read_text, write_text};

/// Remembers the line on which each key was first seen, so that a duplicate names both lines.
pub(crate) struct FirstSeen<K> {
    lines: HashMap<K, usize>,
}

impl<K: Eq + Hash> FirstSeen<K> {
    /// Nothing seen yet.
    pub(crate) fn new() -> Self {
        Self { lines: HashMap::new() }
    }

    /// Record `key` as seen on `line`; `Err(first_line)` when it was seen before.
    pub(crate) fn insert(&mut self, key: K, line: usize) -> std::result::Result<(), usize> {
        match self.lines.entry(key) {
            std::collections::hash_map::Entry::Occupied(e) => Err(*e.get()),
            std::collections::hash_map::Entry::Vacant(e) => {
                e.insert(line);
                Ok(())
            }
        }
    }
}

/// Parse an integer field that must fit a `u32`.
pub(crate) fn parse_u32(source: &Path, line: usize, field: &str, text: &str) -> Result<u32> {
    let v = parse_int(source, line, field, text)?;
    u32::try_from(v).map_err(|_| FormatError::field(source, line, field, format!("out of range 0..={}: {v}", u32::MAX)))
}

/// Parse a finite size: negative is an error, zero too unless `zero_ok`.
pub(crate) fn parse_size(source: &Path, line: usize, field: &str, text: &str, zero_ok: bool) -> Result<f64> {
    let v = parse_finite(source, line, field, text)?;
    if v < 0.0 {
        return Err(FormatError::field(source, line, field, format!("negative size {v}")));
    }
    if v == 0.0 && !zero_ok {
        return Err(FormatError::field(source, line, field, "zero size"));
    }
    Ok(v)
}

/// CSV text with a header, read record by record with the true line of each record. (The csv
/// crate's own positions point before any blank lines it skipped, so they are corrected here.)
pub(crate) struct CsvInput<'a> {
    text: &'a str,
    source: &'a Path,
    reader: csv::Reader<&'a [u8]>,
}

/// The header of a CSV file and the line it is on.
pub(crate) struct Header {
    /// Column names, trimmed.
    pub(crate) names: Vec<String>,
    /// 1-based line of the header.
    pub(crate) line: usize,
}

impl<'a> CsvInput<'a> {
    /// A reader over `text` (fields trimmed, rows of any length: the caller checks the count so
    /// that it can name the line); `source` is the name used in errors.
    pub(crate) fn new(text: &'a str, source: &'a Path) -> Self {
        let reader = csv::ReaderBuilder::new()
            .has_headers(true)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        Self { text, source, reader }
    }

    /// The 1-based line of the record at `pos`, skipping the line breaks the csv crate skipped.
    fn line_of(&self, pos: Option<&csv::Position>) -> usize {
        let Some(pos) = pos else { return 1 };
        let mut line = usize::try_from(pos.line()).unwrap_or(usize::MAX);
        let from = usize::try_from(pos.byte()).unwrap_or(usize::MAX);
        for b in self.text.as_bytes().get(from..).unwrap_or_default() {
            match b {
                b'\n' => line = line.saturating_add(1),
                b'\r' => {}
                _ => break,
            }
        }
        line
    }

    fn error(&self, err: &csv::Error) -> FormatError {
        match err.position() {
            Some(p) => FormatError::line(self.source, self.line_of(Some(p)), err.to_string()),
            None => FormatError::file(self.source, err.to_string()),
        }
    }

    /// Read the header; a file without one is an "empty file" error.
    pub(crate) fn header(&mut self) -> Result<Header> {
        let record = match self.reader.headers() {
            Ok(r) => r.clone(),
            Err(e) => return Err(self.error(&e)),
        };
        if record.iter().all(str::is_empty) {
            return Err(FormatError::file(self.source, "empty file (no header)"));
        }
        Ok(Header { names: record.iter().map(str::to_string).collect(), line: self.line_of(record.position()) })
    }

    /// Call `f(line, record)` for every non-blank record after the header, after checking that
    /// it has `width` fields.
    pub(crate) fn for_each_record(
        &mut self,
        width: usize,
        mut f: impl FnMut(usize, &csv::StringRecord) -> Result<()>,
    ) -> Result<()> {
        let mut record = csv::StringRecord::new();
        loop {
            match self.reader.read_record(&mut record) {
                Ok(false) => return Ok(()),
                Ok(true) => {}
                Err(e) => return Err(self.error(&e)),
            }
            // A line of only whitespace reads as one empty field: not a row.
            if record.len() == 1 && record.get(0).is_some_and(str::is_empty) {
                continue;
            }
            let line = self.line_of(record.position());
            if record.len() != width {
                return Err(FormatError::line(
                    self.source,
                    line,
                    format!("wrong field count: {} (the header has {width})", record.len()),
                ));
            }
            f(line, &record)?;
        }
    }
}

/// Check that the header begins with `expected`, in order, and that no name repeats or is empty;
/// the error names the first column that is missing, misnamed or misplaced.
pub(crate) fn check_header(source: &Path, header: &Header, expected: &[&str]) -> Result<()> {
    let names = &header.names;
    for (i, name) in expected.iter().enumerate() {
        let found = names.get(i).map(String::as_str);
        if found == Some(*name) {
            continue;
        }
        let message = match (names.iter().position(|h| h == name), found) {
            (Some(j), _) => format!("column `{name}` is column {} but must be column {}", j + 1, i + 1),
            (None, Some(other)) => format!("missing column `{name}` (column {} is `{other}`)", i + 1),
            (None, None) => format!("missing column `{name}` (the header has {} columns)", names.len()),
        };
        return Err(FormatError::field(source, header.line, *name, message));
    }
    let mut seen = FirstSeen::new();
    for (i, name) in names.iter().enumerate() {
        if name.is_empty() {
            return Err(FormatError::field(source, header.line, format!("column {}", i + 1), "empty column name"));
        }
        if let Err(first) = seen.insert(name.as_str(), i + 1) {
            return Err(FormatError::field(
                source,
                header.line,
                name.clone(),
                format!("column `{name}` appears twice (columns {first} and {})", i + 1),
            ));
        }
    }
    Ok(())
}

/// Append `value` to `out` (writing into a `String` cannot fail).
pub(crate) fn push_display(out: &mut String, value: impl Display) {
    let _ = write!(out, "{value}");
}

/// Append one CSV field, quoted when it holds a comma, a quote or a line break.
pub(crate) fn push_csv_field(out: &mut String, field: &str) {
    if field.contains([',', '"', '\n', '\r']) {
        out.push('"');
        out.push_str(&field.replace('"', "\"\""));
        out.push('"');
    } else {
        out.push_str(field);
    }
}

/// Append one CSV record and its line break.
pub(crate) fn push_csv_record<'a>(out: &mut String, fields: impl IntoIterator<Item = &'a str>) {
    for (i, field) in fields.into_iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_csv_field(out, field);
    }
    out.push('\n');
}

/// Helpers for the tests of this folder's readers.
#[cfg(test)]
pub(crate) mod test_support {
    use proptest::prelude::*;

    /// Any finite `f64`, zero, subnormal and huge values included.
    pub(crate) fn finite() -> impl Strategy<Value = f64> {
        use prop::num::f64::{NEGATIVE, NORMAL, POSITIVE, SUBNORMAL, ZERO};
        POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO
    }

    /// Any finite `f64` > 0.
    pub(crate) fn positive() -> impl Strategy<Value = f64> {
        use prop::num::f64::{NORMAL, POSITIVE, SUBNORMAL};
        POSITIVE | NORMAL | SUBNORMAL
    }

    /// Any finite `f64` ≥ 0.
    pub(crate) fn non_negative() -> impl Strategy<Value = f64> {
        use prop::num::f64::{NORMAL, POSITIVE, SUBNORMAL, ZERO};
        POSITIVE | NORMAL | SUBNORMAL | ZERO
    }

    /// Random edits of a text: insert, delete or replace characters at random places.
    pub(crate) fn mutated(valid: String) -> impl Strategy<Value = String> {
        let edits = prop::collection::vec((any::<prop::sample::Index>(), 0u8..3, any::<char>(), 0usize..4), 1..6);
        edits.prop_map(move |edits| {
            let mut chars: Vec<char> = valid.chars().collect();
            for (at, kind, c, len) in edits {
                let i = if chars.is_empty() { 0 } else { at.index(chars.len()) };
                match kind {
                    0 => chars.insert(i, c),
                    1 => {
                        let end = (i + len).min(chars.len());
                        chars.drain(i..end);
                    }
                    _ => {
                        if let Some(slot) = chars.get_mut(i) {
                            *slot = c;
                        }
                    }
                }
            }
            chars.into_iter().collect()
        })
    }
}
