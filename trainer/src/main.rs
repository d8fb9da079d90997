//! `vibe-train`: the trainer's command line. Thin: it parses the arguments and dispatches to the
//! library ([`vibe_trainer::cli`]).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    vibe_trainer::cli::dispatch(vibe_trainer::cli::Cli::parse().command)
}
