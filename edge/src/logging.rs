//! Where the edge's `tracing` events go: standard error, one line per event. Under systemd
//! (`JOURNAL_STREAM` set: standard error is the journal) without colours or timestamps, which the
//! journal adds itself; on a terminal with colours. The level is `RUST_LOG` when set, else the
//! configuration's `[log] level` for `run` and `stage` (for the edge's own crates; other crates
//! at `warn`), else errors only.

use std::io::IsTerminal;

/// The filter directives for `level` (one of [`crate::config::LOG_LEVELS`]), `None`: errors only.
pub fn directives(level: Option<&str>) -> String {
    match level {
        Some(l) => format!("warn,vibe_edge={l},vibe_shared={l},vibe_calib={l}"),
        None => "error".into(),
    }
}

/// Install the global subscriber (once, at start-up).
pub fn init(level: Option<&str>) {
    let filter = match std::env::var("RUST_LOG") {
        Ok(v) if !v.trim().is_empty() => tracing_subscriber::EnvFilter::new(v),
        _ => tracing_subscriber::EnvFilter::new(directives(level)),
    };
    let journal = std::env::var_os("JOURNAL_STREAM").is_some();
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(!journal && std::io::stderr().is_terminal());
    if journal {
        builder.without_time().init();
    } else {
        builder.init();
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_level_applies_to_the_edge_crates_and_others_stay_at_warn() {
        assert_eq!(super::directives(Some("debug")), "warn,vibe_edge=debug,vibe_shared=debug,vibe_calib=debug");
        assert_eq!(super::directives(None), "error");
        for l in crate::config::LOG_LEVELS {
            assert!(tracing_subscriber::EnvFilter::try_new(super::directives(Some(l))).is_ok(), "{l}");
        }
    }
}
