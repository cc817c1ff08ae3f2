//! The launcher: starts a distributed run's roles, watches them, and shuts them down cleanly.
//!
//! `--mode process` starts the replay server (DQN family), the learner and N actors as child
//! processes of this binary ([`process`]); `--mode thread` runs the same role functions on
//! threads of this process ([`thread`]). One state machine supervises either ([`supervisor`]):
//! it shows progress by following `episodes.jsonl` ([`follower`]), asks the learner to stop on
//! Ctrl-C/SIGTERM (the launch's stop flag; the learner then stops every role and writes the
//! summary), restarts a dead
//! actor or replay server within a restart intensity ([`intensity`]), resumes the run from its
//! checkpoint when the learner is killed, ends stragglers, and removes every shared-memory file
//! of the run when all are gone.
//!
//! Invariants: the only async (tokio) code of the workspace; it never touches a role's data, only
//! processes, threads, files and signals.

mod follower;
pub mod intensity;
mod process;
pub mod supervisor;
mod thread;

use std::path::PathBuf;

use anyhow::{Context, bail};
use roles::role::{RoleOptions, RunContext};
use roles::run_log::Progress;
use runfiles::Summary;
use tokio::sync::mpsc::unbounded_channel;

use follower::Follower;
use supervisor::{Budgets, Generation, RunState};

/// How roles are run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Separate OS processes.
    Process,
    /// Threads of this process.
    Thread,
}

/// What to launch.
#[derive(Debug, Clone)]
pub struct Launch {
    /// The run (its directory holds the resolved config).
    pub ctx: RunContext,
    /// Processes or threads.
    pub mode: Mode,
    /// How every role behaves. Its stop flag is the user's request to end the run (Ctrl-C,
    /// SIGTERM): the launcher then asks the learner to stop (SIGTERM to its process; role threads
    /// share the flag).
    pub options: RoleOptions,
    /// The binary that runs a role as `<exe> role <name> ...` (process mode).
    pub exe: PathBuf,
    /// The run is resumed: its roles' logs are appended to, not started afresh (the learner
    /// resumes from `checkpoint.bin` by itself).
    pub resume: bool,
}

/// Runs the launch to its end and returns the learner's summary.
pub fn run(launch: &Launch, progress: &mut dyn Progress) -> anyhow::Result<Summary> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the launcher's runtime")?;
    let outcome = runtime.block_on(supervise_run(launch, progress));
    // Whatever happened: nothing of the run stays in shared memory once its roles are gone.
    let cleaned = roles::role::clean_run(&launch.ctx.run);
    outcome?;
    match cleaned {
        Ok(n) => tracing::debug!(files = n, "removed the run's shared-memory files"),
        Err(e) => tracing::warn!("could not remove the run's shared-memory files: {e:#}"),
    }
    launch
        .ctx
        .run_dir
        .read_summary()
        .context("the learner ended without writing its summary")
}

/// Supervises generation after generation until one ends (a killed learner starts the next,
/// from the run's checkpoint).
async fn supervise_run(launch: &Launch, progress: &mut dyn Progress) -> anyhow::Result<()> {
    let ctx = &launch.ctx;
    let stop = &launch.options.stop;
    let (exits_tx, exits) = unbounded_channel();
    let mut state = RunState {
        exits,
        follower: Follower::new(
            ctx.run_dir.episodes_path(),
            ctx.config.episodes,
            ctx.config.env.reward_threshold(),
        ),
        budgets: Budgets::new(),
    };
    let mut resumes = 0u64;
    if launch.mode == Mode::Process {
        process::prepare_logs(launch)?;
    }
    loop {
        let generation = match launch.mode {
            Mode::Process => {
                let mut workers = process::Processes::new(launch, exits_tx.clone());
                supervisor::supervise(ctx, stop, &mut workers, progress, &mut state).await?
            }
            Mode::Thread => {
                let options = launch.options.clone();
                let mut workers = thread::Threads::new(ctx.clone(), options, exits_tx.clone());
                supervisor::supervise(ctx, stop, &mut workers, progress, &mut state).await?
            }
        };
        match generation {
            Generation::Ended => break,
            Generation::LearnerKilled(what) => {
                if !state.budgets.resumes.allow(std::time::Instant::now()) {
                    bail!(
                        "{what}; the run was resumed {resumes} times already ({} at most), giving up",
                        state.budgets.resumes.limit()
                    );
                }
                if !ctx.run_dir.checkpoint_path().exists() {
                    bail!("{what}; there is no checkpoint to resume from");
                }
                // Every role of the dead generation is gone: its files go before the next.
                roles::role::clean_run(&ctx.run).context("cleaning up after the dead roles")?;
                resumes += 1;
                tracing::warn!(resumes, "{what}; resuming the run from its checkpoint");
            }
        }
    }
    state.follower.poll(progress);
    let budgets = &state.budgets;
    let (actors, servers) = (budgets.actors.total(), budgets.replay_servers.total());
    if actors > 0 || servers > 0 {
        tracing::warn!(
            actors,
            replay_servers = servers,
            "roles were restarted during the run"
        );
    }
    if resumes > 0 {
        tracing::warn!(resumes, "the run was resumed from its checkpoint");
    }
    Ok(())
}
