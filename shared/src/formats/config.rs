//! TOML configuration: the one loader every vibe configuration (and the camera file) uses.
//!
//! Configuration structs derive `serde::Deserialize` with `#[serde(deny_unknown_fields)]`, so a
//! misspelt key is an error rather than a silently ignored setting. [`parse_toml`] turns every
//! TOML or serde error into a [`FormatError`] that names the file, the 1-based line (from the
//! error's byte span) and the dotted key path (`tracker.max_age`, `stages[1].name`), recovering
//! the key that an "unknown field" / "missing field" message names.
//!
//! TOML allows `nan` and `inf` as floats; serde accepts them into `f64`. Values that must be
//! finite are checked after parsing with [`check_finite`] (or [`check_positive`]) from a
//! [`Validate`] implementation; [`parse_toml_validated`] runs the check and adds the line of the
//! offending key.
//!
//! ```
//! use serde::Deserialize;
//! use std::path::Path;
//! use vibe_shared::formats::config::{check_positive, parse_toml_validated, Validate};
//!
//! #[derive(Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct Tracker { max_age: u32, gate_m: f64 }
//!
//! impl Validate for Tracker {
//!     fn validate(&self, source: &Path) -> vibe_shared::error::Result<()> {
//!         check_positive(source, "gate_m", self.gate_m).map(|_| ())
//!     }
//! }
//!
//! let err = parse_toml_validated::<Tracker>("max_age = 30\ngate_m = nan\n", Path::new("t.toml"))
//!     .err()
//!     .unwrap();
//! assert_eq!(err.location.line, Some(2));
//! assert_eq!(err.location.field.as_deref(), Some("gate_m"));
//! ```

use super::key_path::render as render_path;
use super::text::{line_at, read_text, strip_bom, write_text};
use crate::error::{FormatError, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::Path;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

/// The file name reported for text that did not come from a file (the writers' errors).
pub const MEMORY: &str = "<memory>";

/// Deepest key path followed when locating a key (TOML itself limits nesting further).
const MAX_DEPTH: usize = 64;

/// A parsed configuration that checks its own values (ranges, finiteness, consistency).
pub trait Validate {
    /// Check the values; errors should name the dotted key ([`FormatError::key`]); the line is
    /// added by [`parse_toml_validated`].
    fn validate(&self, source: &Path) -> Result<()>;
}

/// Parse TOML text into `T`; errors name `source`, the line and the key.
pub fn parse_toml<T: DeserializeOwned>(text: &str, source: &Path) -> Result<T> {
    let text = strip_bom(text);
    toml::from_str::<T>(text).map_err(|e| toml_error(text, source, &e))
}

/// Parse TOML text into `T` and run its [`Validate`] check, adding the key's line to its errors.
pub fn parse_toml_validated<T: DeserializeOwned + Validate>(text: &str, source: &Path) -> Result<T> {
    let value: T = parse_toml(text, source)?;
    value.validate(source).map_err(|e| add_line(e, strip_bom(text)))?;
    Ok(value)
}

/// Read and parse a TOML file into `T`.
pub fn read_toml<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = read_text(path)?;
    parse_toml(&text, path)
}

/// Read, parse and validate a TOML file into `T`.
pub fn read_toml_validated<T: DeserializeOwned + Validate>(path: &Path) -> Result<T> {
    let text = read_text(path)?;
    parse_toml_validated(&text, path)
}

/// Serialise `value` as pretty TOML (errors, e.g. a non-table top level, are reported against
/// [`MEMORY`]).
pub fn format_toml<T: Serialize + ?Sized>(value: &T) -> Result<String> {
    toml::to_string_pretty(value).map_err(|e| FormatError::file(Path::new(MEMORY), format!("cannot write TOML: {e}")))
}

/// Write `value` as pretty TOML to `path` (through a temporary file renamed into place).
pub fn write_toml<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<()> {
    let text = format_toml(value).map_err(|e| FormatError { location: relocate(e.location, path), ..e })?;
    write_text(path, &text)
}

/// `value` if it is finite, else an error naming `key` (TOML allows `nan`, `inf`).
pub fn check_finite(source: &Path, key: &str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(FormatError::key(source, key, format!("not finite: {value}")))
    }
}

/// `value` if it is finite and strictly positive, else an error naming `key`.
pub fn check_positive(source: &Path, key: &str, value: f64) -> Result<f64> {
    let v = check_finite(source, key, value)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(FormatError::key(source, key, format!("must be > 0, got {v}")))
    }
}

/// The 1-based line of the dotted key path `key` (`pose.rotation[1][2]`, `stages[0].name`) in
/// TOML `text`, or of its deepest part that is present; `None` if the text does not parse or
/// no part of the key is present.
pub fn line_of_key(text: &str, key: &str) -> Option<usize> {
    let text = strip_bom(text);
    let root = DeTable::parse(text).ok()?;
    let segs = parse_key_path(key)?;
    let mut found: Option<usize> = None;
    let mut table: &DeTable<'_> = root.get_ref();
    let mut current: Option<&Spanned<DeValue<'_>>> = None;
    for seg in segs.iter().take(MAX_DEPTH) {
        let next = match (seg, current.map(|v| v.get_ref())) {
            (Seg::Key(k), None) => table.get(k.as_str()),
            (Seg::Key(k), Some(DeValue::Table(t))) => t.get(k.as_str()),
            (Seg::Index(i), Some(DeValue::Array(a))) => a.get(*i),
            _ => None,
        };
        let Some(next) = next else { break };
        found = Some(next.span().start);
        if let DeValue::Table(t) = next.get_ref() {
            table = t;
        }
        current = Some(next);
    }
    found.map(|offset| line_at(text, offset))
}

/// Fill in the line of an error that names a key but no line, by looking the key up in `text`.
pub fn add_line(mut err: FormatError, text: &str) -> FormatError {
    if err.location.line.is_none() {
        if let Some(field) = &err.location.field {
            err.location.line = line_of_key(text, field);
        }
    }
    err
}

fn relocate(mut location: crate::error::Location, path: &Path) -> crate::error::Location {
    location.file = path.to_path_buf();
    location
}

type Seg = super::key_path::Seg<String>;

/// Parse a path rendered by [`render_path`]; `None` if it is malformed.
fn parse_key_path(path: &str) -> Option<Vec<Seg>> {
    let mut segs = Vec::new();
    let mut chars = path.chars().peekable();
    let mut expect_key = true;
    while let Some(&c) = chars.peek() {
        match c {
            '.' => {
                chars.next();
                expect_key = true;
            }
            '[' => {
                chars.next();
                let mut digits = String::new();
                loop {
                    match chars.next()? {
                        ']' => break,
                        d if d.is_ascii_digit() => digits.push(d),
                        _ => return None,
                    }
                }
                segs.push(Seg::Index(digits.parse().ok()?));
                expect_key = false;
            }
            '"' => {
                if !expect_key {
                    return None;
                }
                chars.next();
                let mut key = String::new();
                loop {
                    match chars.next()? {
                        '"' => break,
                        '\\' => key.push(chars.next()?),
                        ch => key.push(ch),
                    }
                }
                segs.push(Seg::Key(key));
                expect_key = false;
            }
            _ => {
                if !expect_key {
                    return None;
                }
                let mut key = String::new();
                while let Some(&ch) = chars.peek() {
                    if ch == '.' || ch == '[' {
                        break;
                    }
                    key.push(ch);
                    chars.next();
                }
                segs.push(Seg::Key(key));
                expect_key = false;
            }
        }
    }
    Some(segs)
}

fn contains(span: &std::ops::Range<usize>, offset: usize) -> bool {
    (span.start <= offset && offset < span.end) || (span.start == span.end && span.start == offset)
}

/// The key path of the deepest key or value whose span holds `offset`. The whole tree is
/// searched: a table opened by a `[header]` has the header as its span, not its contents.
fn path_at_offset(root: &DeTable<'_>, offset: usize) -> Vec<Seg> {
    let mut best: Vec<Seg> = Vec::new();
    let mut stack: Pending<'_, '_> = Vec::new();
    visit_table(root, &[], offset, &mut best, &mut stack);
    while let Some((path, value)) = stack.pop() {
        match value {
            DeValue::Table(t) => visit_table(t, &path, offset, &mut best, &mut stack),
            DeValue::Array(a) => {
                for (i, v) in a.iter().enumerate() {
                    let mut p = path.clone();
                    p.push(Seg::Index(i));
                    if contains(&v.span(), offset) && p.len() > best.len() {
                        best = p.clone();
                    }
                    if p.len() < MAX_DEPTH {
                        stack.push((p, v.get_ref()));
                    }
                }
            }
            _ => {}
        }
    }
    best
}

type Pending<'a, 'i> = Vec<(Vec<Seg>, &'a DeValue<'i>)>;

/// One table of [`path_at_offset`]: record a key or value holding `offset`, queue the values.
fn visit_table<'a, 'i>(
    table: &'a DeTable<'i>,
    path: &[Seg],
    offset: usize,
    best: &mut Vec<Seg>,
    stack: &mut Pending<'a, 'i>,
) {
    for (k, v) in table.iter() {
        let mut p = path.to_vec();
        p.push(Seg::Key(k.get_ref().to_string()));
        if (contains(&k.span(), offset) || contains(&v.span(), offset)) && p.len() > best.len() {
            *best = p.clone();
        }
        if p.len() < MAX_DEPTH {
            stack.push((p, v.get_ref()));
        }
    }
}

/// The name in backticks after `prefix` in a serde message (`unknown field `foo`, expected ...`).
fn named_field(message: &str, prefix: &str) -> Option<String> {
    let rest = &message[message.find(prefix)? + prefix.len()..];
    let rest = rest.strip_prefix('`')?;
    let end = rest.find('`')?;
    Some(rest[..end].to_string())
}

/// Convert a toml error into ours: file, line from the span, dotted key.
fn toml_error(text: &str, source: &Path, e: &toml::de::Error) -> FormatError {
    let message = e.message().trim().to_string();
    let span = e.span();
    let line = span.as_ref().map(|s| line_at(text, s.start));
    let mut segs = match (&span, DeTable::parse(text)) {
        (Some(s), Ok(root)) => path_at_offset(root.get_ref(), s.start),
        _ => Vec::new(),
    };
    let named = named_field(&message, "unknown field ")
        .or_else(|| named_field(&message, "missing field "))
        .or_else(|| named_field(&message, "duplicate field "));
    if let Some(name) = named {
        let already = matches!(segs.last(), Some(Seg::Key(k)) if *k == name);
        if !already {
            segs.push(Seg::Key(name));
        }
    }
    let field = if segs.is_empty() { None } else { Some(render_path(&segs)) };
    FormatError { location: crate::error::Location { file: source.to_path_buf(), line, field }, message }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use serde::Deserialize;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Stage {
        name: String,
        threads: u32,
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Tracker {
        max_age: u32,
        gate_m: f64,
        #[serde(default)]
        verbose: bool,
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Config {
        name: String,
        tracker: Tracker,
        #[serde(default)]
        stages: Vec<Stage>,
    }

    impl Validate for Config {
        fn validate(&self, source: &Path) -> Result<()> {
            check_positive(source, "tracker.gate_m", self.tracker.gate_m)?;
            for (i, s) in self.stages.iter().enumerate() {
                if s.threads == 0 {
                    return Err(FormatError::key(source, format!("stages[{i}].threads"), "must be > 0"));
                }
            }
            Ok(())
        }
    }

    const GOOD: &str = "name = \"edge\"\n\n[tracker]\nmax_age = 30\ngate_m = 2.5\n\n[[stages]]\nname = \"detect\"\nthreads = 2\n\n[[stages]]\nname = \"track\"\nthreads = 1\n";

    fn p() -> &'static Path {
        Path::new("cfg.toml")
    }

    #[test]
    fn good_file_parses() {
        let c: Config = parse_toml_validated(GOOD, p()).unwrap();
        assert_eq!(c.tracker.max_age, 30);
        assert_eq!(c.stages.len(), 2);
        assert!(!c.tracker.verbose);
    }

    #[test]
    fn unknown_field_names_line_and_key() {
        let text = GOOD.replace("gate_m = 2.5\n", "gate_m = 2.5\ngate_px = 3\n");
        let e = parse_toml::<Config>(&text, p()).unwrap_err();
        assert_eq!(e.location.file, p());
        assert_eq!(e.location.line, Some(6));
        assert_eq!(e.location.field.as_deref(), Some("tracker.gate_px"));
        assert!(e.message.contains("unknown field"), "{e}");
        let e = parse_toml::<Config>("colour = 1\n", p()).unwrap_err();
        assert_eq!(e.location.line, Some(1));
        assert_eq!(e.location.field.as_deref(), Some("colour"));
        // inside an inline table
        let e =
            parse_toml::<Config>("name = \"x\"\ntracker = { max_age = 1, gate_m = 1.0, foo = 2 }\n", p()).unwrap_err();
        assert_eq!(e.location.line, Some(2));
        assert_eq!(e.location.field.as_deref(), Some("tracker.foo"));
    }

    #[test]
    fn wrong_type_names_key_and_line() {
        let text = GOOD.replace("max_age = 30", "max_age = \"thirty\"");
        let e = parse_toml::<Config>(&text, p()).unwrap_err();
        assert_eq!(e.location.line, Some(4));
        assert_eq!(e.location.field.as_deref(), Some("tracker.max_age"));
        let text = GOOD.replace("threads = 1", "threads = -1");
        let e = parse_toml::<Config>(&text, p()).unwrap_err();
        assert_eq!(e.location.line, Some(13));
        assert_eq!(e.location.field.as_deref(), Some("stages[1].threads"));
        let e = parse_toml::<Config>("name = 3\n", p()).unwrap_err();
        assert_eq!(e.location.line, Some(1));
        assert_eq!(e.location.field.as_deref(), Some("name"));
    }

    #[test]
    fn missing_field_is_named() {
        let text = GOOD.replace("max_age = 30\n", "");
        let e = parse_toml::<Config>(&text, p()).unwrap_err();
        assert_eq!(e.location.line, Some(3));
        assert_eq!(e.location.field.as_deref(), Some("tracker.max_age"));
        assert!(e.message.contains("missing field"), "{e}");
    }

    #[test]
    fn empty_file_is_an_error() {
        let e = parse_toml::<Config>("", p()).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("name"));
        assert_eq!(e.location.line, Some(1));
        let e = parse_toml::<Config>("\u{feff}", p()).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("name"));
    }

    #[test]
    fn syntax_error_has_line() {
        let e = parse_toml::<Config>("name = \"x\"\n[tracker\n", p()).unwrap_err();
        assert_eq!(e.location.line, Some(2));
        assert_eq!(e.location.field, None);
        let e = parse_toml::<Config>("name = \"x\"\nname = \"y\"\n", p()).unwrap_err();
        assert_eq!(e.location.line, Some(2));
    }

    #[test]
    fn non_finite_floats_are_caught() {
        for bad in ["nan", "inf", "-inf", "+nan"] {
            let text = GOOD.replace("gate_m = 2.5", &format!("gate_m = {bad}"));
            let e = parse_toml_validated::<Config>(&text, p()).unwrap_err();
            assert_eq!(e.location.line, Some(5), "{bad}");
            assert_eq!(e.location.field.as_deref(), Some("tracker.gate_m"));
            assert!(e.message.contains("not finite"), "{e}");
        }
        let e = check_finite(p(), "a.b", f64::NAN).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("a.b"));
        assert_eq!(check_finite(p(), "a", 1.5).unwrap(), 1.5);
        assert!(check_positive(p(), "a", 0.0).is_err());
        let text = GOOD.replace("threads = 1", "threads = 0");
        let e = parse_toml_validated::<Config>(&text, p()).unwrap_err();
        assert_eq!(e.location.line, Some(13));
        assert_eq!(e.location.field.as_deref(), Some("stages[1].threads"));
    }

    #[test]
    fn key_lines() {
        assert_eq!(line_of_key(GOOD, "name"), Some(1));
        assert_eq!(line_of_key(GOOD, "tracker"), Some(3));
        assert_eq!(line_of_key(GOOD, "tracker.gate_m"), Some(5));
        assert_eq!(line_of_key(GOOD, "stages[1].name"), Some(12));
        assert_eq!(line_of_key(GOOD, "tracker.absent"), Some(3));
        assert_eq!(line_of_key(GOOD, "absent"), None);
        assert_eq!(line_of_key("x = [\n 1,\n 2,\n]\n", "x[1]"), Some(3));
        assert_eq!(line_of_key("\"a b\" = 1\n", "\"a b\""), Some(1));
        assert_eq!(line_of_key("not toml [", "a"), None);
        assert_eq!(line_of_key(GOOD, "a[x]"), None);
    }

    #[test]
    fn paths_render_and_parse() {
        let segs = vec![Seg::Key("a".into()), Seg::Index(3), Seg::Key("b c".into()), Seg::Key("d".into())];
        let s = render_path(&segs);
        assert_eq!(s, "a[3].\"b c\".d");
        assert_eq!(parse_key_path(&s), Some(segs));
    }

    #[test]
    fn write_then_read() {
        let c: Config = parse_toml(GOOD, p()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        write_toml(&path, &c).unwrap();
        let back: Config = read_toml_validated(&path).unwrap();
        assert_eq!(back, c);
        assert!(!dir.path().join("c.toml.tmp").exists());
        let e = read_toml::<Config>(&dir.path().join("missing.toml")).unwrap_err();
        assert!(e.message.contains("cannot read"));
        let e = write_toml(&dir.path().join("no/such/dir/c.toml"), &c).unwrap_err();
        assert!(e.message.contains("cannot write"));
        std::fs::write(&path, b"name = \"\xff\"\n").unwrap();
        let e = read_toml::<Config>(&path).unwrap_err();
        assert_eq!(e.location.line, Some(1));
        // a bare value cannot be a TOML document
        let e = write_toml(&path, &3u32).unwrap_err();
        assert_eq!(e.location.file, path);
    }

    proptest! {
        #[test]
        fn arbitrary_text_never_panics(text in "\\PC{0,200}") {
            let _ = parse_toml::<Config>(&text, p());
            let _ = parse_toml_validated::<Config>(&text, p());
            let _ = line_of_key(&text, "tracker.gate_m");
        }

        #[test]
        fn tomlish_text_never_panics(text in "[a-z_\\[\\]{}=\"., \n0-9-]{0,200}") {
            let _ = parse_toml::<Config>(&text, p());
            let _ = line_of_key(&text, &text);
        }

        #[test]
        fn round_trip(name in "\\PC{0,20}", max_age in any::<u32>(), gate in 1e-6f64..1e6, verbose in any::<bool>(),
                      stages in prop::collection::vec(("[a-z]{1,8}", 1u32..64), 0..4)) {
            let c = Config {
                name,
                tracker: Tracker { max_age, gate_m: gate, verbose },
                stages: stages.into_iter().map(|(name, threads)| Stage { name, threads }).collect(),
            };
            let text = format_toml(&c).unwrap();
            let back: Config = parse_toml_validated(&text, p()).unwrap();
            prop_assert_eq!(back, c);
        }
    }
}
