// Shared by the four binaries through `#[path]`; each uses only its part.
#![allow(dead_code)]

//! What the `learner`, `actor` and `replay-server` binaries (and `fulcrum role ...`, which the
//! launcher starts) share: their flags, and running one role with signals handled.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use roles::role::{RoleOptions, RunContext, StopFlag};

/// Flags every role takes.
#[derive(Debug, Clone, clap::Args)]
pub struct RoleArgs {
    /// The run directory (its config.toml is the run's resolved config).
    #[arg(long)]
    pub run_dir: PathBuf,
    /// The run id [default: derived from the run directory, the same for every role].
    #[arg(long)]
    pub run_id: Option<String>,
    /// Actors wait for the learner after every message, in turn (exact equality with the local
    /// backend).
    #[arg(long)]
    pub lockstep: bool,
    /// The learner ends the run as soon as it is solved (trailing 10-episode mean >= 475).
    #[arg(long)]
    pub until_solved: bool,
    /// Seconds to wait for a peer (the learner's first params, the replay server) before giving up.
    #[arg(long, default_value_t = 30.0, value_parser = seconds, allow_negative_numbers = true)]
    pub connect_timeout: f64,
    /// Learner: steps between two checkpoints (checkpoint.bin in the run directory; a learner
    /// started on a run directory that holds one resumes the run from it).
    #[arg(long, default_value_t = roles::role::CHECKPOINT_EVERY, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
    /// Actor: how many processes of this actor index ran before this one (a supervisor that
    /// restarts it counts them); a replacement draws fresh random streams.
    #[arg(long, default_value_t = 0)]
    pub restart: u64,
}

fn seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v < 1e6 => Ok(v),
        _ => Err(format!(
            "expected a positive number of seconds, got {text:?}"
        )),
    }
}

/// Which role to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RoleKind {
    /// The learner.
    Learner,
    /// Actor K.
    Actor(usize),
    /// The replay server.
    ReplayServer,
}

/// Logs to stderr (a role's log file when the launcher started it: no colour codes then).
pub fn init_tracing() {
    use std::io::IsTerminal as _;
    tracing_subscriber::fmt()
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
}

/// Runs one role to its end; Ctrl-C or SIGTERM asks it to finish cleanly.
pub fn run_role(kind: RoleKind, args: &RoleArgs) -> anyhow::Result<()> {
    let ctx = RunContext::open(&args.run_dir, args.run_id.as_deref())?;
    let stop = StopFlag::new();
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.set()).context("installing the Ctrl-C/SIGTERM handler")?;
    let options = RoleOptions {
        lockstep: args.lockstep,
        connect_timeout: Duration::from_secs_f64(args.connect_timeout),
        stop,
        until_solved: args.until_solved,
        checkpoint_every: args.checkpoint_every,
        restart: args.restart,
    };
    let result = run_kind(kind, &ctx, &options);
    // The last role of a run to leave removes its files, however it ended (an actor that gave up
    // waiting for a learner leaves nothing behind either); while others live this is refused.
    if let Err(e) = roles::role::clean_run(&ctx.run) {
        tracing::debug!("run files left to the other roles: {e:#}");
    }
    result
}

fn run_kind(kind: RoleKind, ctx: &RunContext, options: &RoleOptions) -> anyhow::Result<()> {
    match kind {
        RoleKind::Learner => {
            let summary = roles::learner::run(ctx, options, &mut roles::run_log::NoProgress)?;
            tracing::info!(
                episodes = summary.episodes,
                solved_episode = summary.solved_episode,
                eval_return_mean = summary.eval_return_mean,
                "run finished; summary written"
            );
        }
        RoleKind::Actor(k) => {
            roles::actor::run(ctx, k, options)?;
        }
        RoleKind::ReplayServer => {
            roles::replay_server::run(ctx, options)?;
        }
    }
    Ok(())
}

/// `main` of a standalone role binary.
pub fn main_of(kind: impl FnOnce() -> (RoleKind, RoleArgs)) -> ExitCode {
    let (kind, args) = kind();
    init_tracing();
    match run_role(kind, &args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(2)
        }
    }
}
