//! `vibe-policy`: drive a recorded window with an exported policy through the runtime (the
//! reference a simulator integration is checked against); the commands are `vibe_policy::cli`.

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    match vibe_policy::cli::run(vibe_policy::cli::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
