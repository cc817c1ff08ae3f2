//! `replay-server --run-dir DIR`: the replay server of a distributed DQN-family run.

use std::process::ExitCode;

use clap::Parser;
use roles::cli::RoleArgs;
use roles::role::Role;

/// The replay server of a run: inserts the actors' rollouts, serves the learner's batches.
#[derive(Debug, Parser)]
#[command(name = "replay-server", version, about)]
struct Cli {
    #[command(flatten)]
    role: RoleArgs,
}

fn main() -> ExitCode {
    roles::cli::role_main(Role::ReplayServer, &Cli::parse().role)
}
