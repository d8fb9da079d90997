//! `vibe-edge`: the roadside binary's command line. Thin: every command calls the library.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// vibe edge: runs on the camera host. Reads frames, detects road users with an ONNX model,
/// tracks them on the ground plane and writes trajectory files safely to disk.
///
/// ONNX Runtime is loaded at run time from $ORT_DYLIB_PATH, else from the .deps/ folder that
/// scripts/setup filled when this binary was built, else from lib/ beside the binary.
#[derive(Parser, Debug)]
#[command(name = "vibe-edge", version, about, long_about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Check this host's native stack: ONNX Runtime runs a reference model, OpenCV writes and
    /// decodes a video through FFmpeg, iceoryx2 moves detection batches through shared memory.
    ///
    /// Prints one line per check; exits with status 1 if any check fails.
    Doctor,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt().with_env_filter(tracing_subscriber::EnvFilter::from_default_env()).with_writer(std::io::stderr).init();
    let cli = Cli::parse();
    match cli.command {
        Command::Doctor => {
            let checks = vibe_edge::doctor::run_checks();
            for c in &checks {
                println!("{:<4} {:<12} {}", if c.ok { "ok" } else { "FAIL" }, c.name, c.detail);
            }
            if checks.iter().all(|c| c.ok) {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
