//! The commands of the `vibe-edge` binary: each file holds a command's arguments and what it
//! runs (the binary only parses and dispatches; the work is in the library modules).

pub mod bench;
pub mod config;
pub mod crops;
pub mod detect;
pub mod quantize;
pub mod run;
pub mod ship;
pub mod track;

/// The edge's progress bar: frames on a terminal (with a message where one is set), hidden
/// elsewhere (journald, CI logs).
pub fn progress_bar(terminal: bool) -> indicatif::ProgressBar {
    if !terminal {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(0);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} frames {per_sec} {msg}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}
