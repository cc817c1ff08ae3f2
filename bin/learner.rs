//! `learner --run-dir DIR`: the learner of a distributed run (started by `fulcrum train`, or by
//! hand; see deploy/README.md).

use std::process::ExitCode;

use roles::cli::RoleArgs;
use roles::role::Role;

/// The learner of a run: learns from the actors, publishes params, writes the run's logs.
#[derive(Debug, clap::Parser)]
#[command(name = "learner", version)]
struct Cli {
    #[command(flatten)]
    role: RoleArgs,
}

fn main() -> ExitCode {
    let cli: Cli = roles::cli::parse_for(Role::Learner);
    roles::cli::role_main(Role::Learner, &cli.role)
}
