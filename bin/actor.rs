//! `actor --run-dir DIR --actor-idx K`: one actor of a distributed run.

use std::process::ExitCode;

use clap::Parser;
use roles::cli::RoleArgs;
use roles::role::Role;

/// One actor of a run: steps its envs with the learner's params and sends what it saw.
#[derive(Debug, Parser)]
#[command(name = "actor", version, about)]
struct Cli {
    /// This actor's index (0 to actors - 1).
    #[arg(long)]
    actor_idx: usize,
    #[command(flatten)]
    role: RoleArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    roles::cli::role_main(Role::Actor(cli.actor_idx), &cli.role)
}
