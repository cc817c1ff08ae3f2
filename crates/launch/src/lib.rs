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

use std::ffi::OsString;
use std::path::PathBuf;

use anyhow::{Context, bail};
use roles::role::{Role, RoleOptions, RunContext};
use rundir::run_log::Progress;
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

/// What the launcher supervises: a role of the run, or this host's bridge to the others.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Member {
    /// A role (learner, replay server, actor).
    Role(Role),
    /// The bridge (`<exe> role bridge ...`).
    Bridge,
}

impl std::fmt::Display for Member {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Member::Role(role) => write!(f, "{role}"),
            Member::Bridge => f.write_str(roles::role::BRIDGE),
        }
    }
}

/// Where this launch stands among the run's hosts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Site {
    /// Every role of the run on this host.
    Alone,
    /// The learner's host: the actors `remote_actors` run on other hosts, and a bridge started
    /// with the flags `bridge` listens for them. The learner starts once they have all joined.
    Hub {
        /// The bridge's flags after `role bridge`.
        bridge: Vec<OsString>,
        /// The indices of the actors of other hosts.
        remote_actors: Vec<usize>,
    },
    /// An actor host: its actors `actors` and a bridge (flags `bridge`) to the hub; the launch
    /// ends when the bridge does (the run is over, or the hub is gone for good).
    ActorHost {
        /// The bridge's flags after `role bridge`.
        bridge: Vec<OsString>,
        /// The indices of this host's actors.
        actors: Vec<usize>,
    },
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
    /// This host among the run's hosts.
    pub site: Site,
}

/// How a launch ended.
#[derive(Debug, Clone)]
pub enum Launched {
    /// The learner's host: the learner's summary.
    Trained(Box<Summary>),
    /// An actor host: its roles ran until the learner's host stopped the run.
    ActorHost,
    /// Ctrl-C or SIGTERM came before the learner started (a hub waiting for its remote actors):
    /// what had happened. No summary: nothing was trained.
    StoppedBeforeLearning(String),
}

/// Runs the launch to its end and says how it ended.
pub fn run(launch: &Launch, progress: &mut dyn Progress) -> anyhow::Result<Launched> {
    if launch.mode == Mode::Thread && launch.site != Site::Alone {
        bail!(
            "a run across hosts runs its roles as processes (--mode process): the bridge cannot run on the launcher's threads"
        );
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the launcher's runtime")?;
    let outcome = runtime.block_on(supervise_run(launch, progress));
    // Whatever happened: nothing of the run stays in shared memory once its roles are gone.
    let cleaned = roles::role::clean_run(&launch.ctx.run);
    let stopped_before_learning = outcome?;
    match cleaned {
        Ok(n) => tracing::debug!(files = n, "removed the run's shared-memory files"),
        Err(e) => tracing::warn!("could not remove the run's shared-memory files: {e:#}"),
    }
    if let Some(what) = stopped_before_learning {
        return Ok(Launched::StoppedBeforeLearning(what));
    }
    if let Site::ActorHost { .. } = launch.site {
        return Ok(Launched::ActorHost);
    }
    launch
        .ctx
        .run_dir
        .read_summary()
        .map(|s| Launched::Trained(Box::new(s)))
        .context("the learner ended without writing its summary")
}

/// Supervises generation after generation until one ends (a killed learner starts the next,
/// from the run's checkpoint); returns what happened when a stop came before the learner
/// started.
async fn supervise_run(
    launch: &Launch,
    progress: &mut dyn Progress,
) -> anyhow::Result<Option<String>> {
    let ctx = &launch.ctx;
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
        let (site, first) = (&launch.site, resumes == 0);
        let generation = match launch.mode {
            Mode::Process => {
                let mut workers = process::Processes::new(launch, exits_tx.clone());
                supervisor::supervise(
                    ctx,
                    site,
                    &launch.options,
                    &mut workers,
                    progress,
                    &mut state,
                    first,
                )
                .await?
            }
            Mode::Thread => {
                let options = launch.options.clone();
                let mut workers = thread::Threads::new(ctx.clone(), options, exits_tx.clone());
                supervisor::supervise(
                    ctx,
                    site,
                    &launch.options,
                    &mut workers,
                    progress,
                    &mut state,
                    first,
                )
                .await?
            }
        };
        match generation {
            Generation::Ended => break,
            Generation::StoppedBeforeLearning(what) => return Ok(Some(what)),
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
    let bridges = budgets.bridges.total();
    if actors > 0 || servers > 0 || bridges > 0 {
        tracing::warn!(
            actors,
            replay_servers = servers,
            bridges,
            "roles were restarted during the run"
        );
    }
    if resumes > 0 {
        tracing::warn!(resumes, "the run was resumed from its checkpoint");
    }
    Ok(None)
}
