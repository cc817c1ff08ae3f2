//! `actor --run-dir DIR --actor-idx K`: one actor of a distributed run.

use std::process::ExitCode;

use roles::role::Role;
use roles::role_flags::RoleArgs;

/// One actor of a run: steps its envs with the learner's params and sends what it saw.
#[derive(Debug, clap::Parser)]
#[command(name = "actor", version)]
struct Cli {
    /// This actor's index (0 to actors - 1).
    #[arg(long)]
    actor_idx: usize,
    #[command(flatten)]
    role: RoleArgs,
}

fn main() -> ExitCode {
    // Any index will do for choosing the flags its `--help` shows.
    let cli: Cli = roles::role_flags::parse_for(Role::Actor(0));
    roles::role_flags::role_main(Role::Actor(cli.actor_idx), &cli.role)
}
