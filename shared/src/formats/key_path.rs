//! The key path an error names (`tracker.max_age`, `features[3].geometry.coordinates[0]`): one
//! step type and one renderer for the TOML and the GeoJSON readers.

/// One step of a key path: a key (`String` when it came from a file, `&'static str` when the
/// reader names it) or an array index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Seg<K> {
    Key(K),
    Index(usize),
}

/// Render a key path as `a.b[2].c`, quoting keys that are not bare TOML keys (`"b c"`).
pub(crate) fn render<K: AsRef<str>>(segs: &[Seg<K>]) -> String {
    let mut out = String::new();
    for seg in segs {
        match seg {
            Seg::Key(k) => {
                let k = k.as_ref();
                if !out.is_empty() {
                    out.push('.');
                }
                let bare = !k.is_empty() && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
                if bare {
                    out.push_str(k);
                } else {
                    out.push('"');
                    out.push_str(&k.replace('\\', "\\\\").replace('"', "\\\""));
                    out.push('"');
                }
            }
            Seg::Index(i) => {
                out.push('[');
                out.push_str(&i.to_string());
                out.push(']');
            }
        }
    }
    out
}
