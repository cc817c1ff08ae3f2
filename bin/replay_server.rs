//! `replay-server --run-dir DIR`: the replay server of a distributed DQN-family run.

use std::process::ExitCode;

use roles::cli::RoleArgs;
use roles::role::Role;

/// The replay server of a run: inserts the actors' rollouts, serves the learner's batches.
#[derive(Debug, clap::Parser)]
#[command(name = "replay-server", version)]
struct Cli {
    #[command(flatten)]
    role: RoleArgs,
}

fn main() -> ExitCode {
    let cli: Cli = roles::cli::parse_for(Role::ReplayServer);
    roles::cli::role_main(Role::ReplayServer, &cli.role)
}
