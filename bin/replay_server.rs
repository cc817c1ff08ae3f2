//! `replay-server --run-dir DIR`: the replay server of a distributed DQN-family run.

use std::process::ExitCode;

use clap::Parser;

#[path = "role_cli.rs"]
mod role_cli;

/// The replay server of a run: inserts the actors' rollouts, serves the learner's batches.
#[derive(Debug, Parser)]
#[command(name = "replay-server", version, about)]
struct Cli {
    #[command(flatten)]
    role: role_cli::RoleArgs,
}

fn main() -> ExitCode {
    role_cli::main_of(|| (role_cli::RoleKind::ReplayServer, Cli::parse().role))
}
