//! `learner --run-dir DIR`: the learner of a distributed run (started by `fulcrum train`, or by
//! hand; see deploy/README.md).

use std::process::ExitCode;

use clap::Parser;

#[path = "role_cli.rs"]
mod role_cli;

/// The learner of a run: learns from the actors, publishes params, writes the run's logs.
#[derive(Debug, Parser)]
#[command(name = "learner", version, about)]
struct Cli {
    #[command(flatten)]
    role: role_cli::RoleArgs,
}

fn main() -> ExitCode {
    role_cli::main_of(|| (role_cli::RoleKind::Learner, Cli::parse().role))
}
