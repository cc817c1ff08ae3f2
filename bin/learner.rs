//! `learner --run-dir DIR`: the learner of a distributed run (started by `fulcrum train`, or by
//! hand; see deploy/README.md).

use std::process::ExitCode;

use clap::Parser;
use roles::cli::RoleArgs;
use roles::role::Role;

/// The learner of a run: learns from the actors, publishes params, writes the run's logs.
#[derive(Debug, Parser)]
#[command(name = "learner", version, about)]
struct Cli {
    #[command(flatten)]
    role: RoleArgs,
}

fn main() -> ExitCode {
    roles::cli::role_main(Role::Learner, &Cli::parse().role)
}
