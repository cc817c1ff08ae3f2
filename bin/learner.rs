//! `learner --run-dir DIR`: the learner of a distributed run (started by `fulcrum train`, or by
//! hand; see deploy/README.md).

use std::process::ExitCode;

use roles::role::Role;
use roles::role_flags::RoleArgs;

/// The learner of a run: learns from the actors, publishes params, writes the run's logs.
#[derive(Debug, clap::Parser)]
#[command(name = "learner", version)]
struct Cli {
    #[command(flatten)]
    role: RoleArgs,
}

fn main() -> ExitCode {
    let cli: Cli = roles::role_flags::parse_for(Role::Learner);
    roles::role_flags::role_main(Role::Learner, &cli.role)
}
