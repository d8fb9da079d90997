//! `vibe-train`: the trainer's command line. Thin: every command calls the library.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// vibe trainer: learns, from trajectories recorded by the edge, driving policies that behave like
/// the road users a traffic camera filmed, and exports them as ONNX for simulators.
///
/// Runs offline (nightly). Native parts (libtorch) come from scripts/setup.
#[derive(Parser, Debug)]
#[command(name = "vibe-train", version, about, long_about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Check this host's native stack: trains a tiny network with libtorch and solves a bounded
    /// least-squares problem with clarabel, printing one line per check.
    ///
    /// Exits with status 1 if any check fails.
    Doctor,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt().with_env_filter(tracing_subscriber::EnvFilter::from_default_env()).with_writer(std::io::stderr).init();
    let cli = Cli::parse();
    match cli.command {
        Command::Doctor => report(&vibe_trainer::doctor::run_checks()),
    }
}

fn report(checks: &[vibe_trainer::doctor::Check]) -> ExitCode {
    for c in checks {
        println!("{:<4} {:<16} {}", if c.ok { "ok" } else { "FAIL" }, c.name, c.detail);
    }
    if checks.iter().all(|c| c.ok) {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
