//! `bridge --run-dir DIR --listen HOST:PORT | --connect HOST:PORT --bundle FILE`: a run's bridge
//! to other hosts (one per host).

use std::process::ExitCode;

use clap::Parser as _;

/// A run's bridge to other hosts: on the learner's host it listens, on each actor host it
/// connects; the actors' messages go up, params and control come down, over mutual TLS.
#[derive(Debug, clap::Parser)]
#[command(name = "bridge", version)]
struct Cli {
    #[command(flatten)]
    bridge: bridge::BridgeArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    roles::role_flags::init_tracing();
    match bridge::run_role(&cli.bridge) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(2)
        }
    }
}
