//! `actor --run-dir DIR --actor-idx K`: one actor of a distributed run.

use std::process::ExitCode;

use clap::Parser;

#[path = "role_cli.rs"]
mod role_cli;

/// One actor of a run: steps its envs with the learner's params and sends what it saw.
#[derive(Debug, Parser)]
#[command(name = "actor", version, about)]
struct Cli {
    /// This actor's index (0 to actors - 1).
    #[arg(long)]
    actor_idx: usize,
    #[command(flatten)]
    role: role_cli::RoleArgs,
}

fn main() -> ExitCode {
    role_cli::main_of(|| {
        let cli = Cli::parse();
        (role_cli::RoleKind::Actor(cli.actor_idx), cli.role)
    })
}
