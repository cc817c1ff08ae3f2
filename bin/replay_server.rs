//! `replay-server --run-dir DIR`: the replay server of a distributed DQN-family run.

use std::process::ExitCode;

use roles::role::Role;
use roles::role_flags::RoleArgs;

/// The replay server of a run: inserts the actors' rollouts, serves the learner's batches.
#[derive(Debug, clap::Parser)]
#[command(name = "replay-server", version)]
struct Cli {
    #[command(flatten)]
    role: RoleArgs,
}

fn main() -> ExitCode {
    let cli: Cli = roles::role_flags::parse_for(Role::ReplayServer);
    roles::role_flags::role_main(Role::ReplayServer, &cli.role)
}
