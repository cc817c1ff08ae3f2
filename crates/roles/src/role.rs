//! What every role of a distributed run stands on: the run directory, its config, the run id,
//! the shapes every message must have, how a role is told to stop, and the run's shared memory.
//! Nothing here calls a role ([`crate::start`] does).

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use ipc::params::Expect;
use rl::ValidConfig;

use rundir::run_dir::RunDir;

pub use ipc::names::{BRIDGE, Role, RunId};

/// A run's id from its directory: the same directory always gives the same id, two directories
/// (two runs at once) give different ones. FNV-1a of the canonical path, 12 hex digits.
pub fn run_id_of(dir: &Path) -> anyhow::Result<RunId> {
    let canonical = dir
        .canonicalize()
        .with_context(|| format!("cannot resolve run directory {}", dir.display()))?;
    use std::hash::Hasher as _;
    let mut hasher = fnv::FnvHasher::default();
    hasher.write(canonical.as_os_str().as_encoded_bytes());
    let hash = hasher.finish();
    Ok(RunId::new(&format!("r{:012x}", hash & 0xffff_ffff_ffff))?)
}

/// A role's view of its run.
#[derive(Debug, Clone)]
pub struct RunContext {
    /// The run directory.
    pub run_dir: RunDir,
    /// Its resolved config.
    pub config: ValidConfig,
    /// The run id (iceoryx2 names and prefix).
    pub run: RunId,
    /// The config hash, layout hash and param count every params-shaped message must carry.
    pub expect: Expect,
}

/// Runs `f`; a Gymnasium env that failed in its Python worker ([`envs::gym::EnvFailure`]) ends
/// it as an error naming the env (any other panic goes on unwinding).
pub fn catching_env_failures<T>(f: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(result) => result,
        Err(payload) => match payload.downcast::<envs::gym::EnvFailure>() {
            Ok(failure) => Err(anyhow::anyhow!("{failure}")),
            Err(other) => std::panic::resume_unwind(other),
        },
    }
}

/// Keeps the panic hook quiet for a Gymnasium env's failure, which [`catching_env_failures`]
/// turns into the role's error (printed once, without a backtrace); every other panic is
/// reported as before.
pub fn quiet_env_failures() {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if info
            .payload()
            .downcast_ref::<envs::gym::EnvFailure>()
            .is_none()
        {
            report(info);
        }
    }));
}

impl RunContext {
    /// Opens the run in `dir` (which must hold a valid `config.toml`); `run_id` overrides the id
    /// derived from the directory.
    pub fn open(dir: &Path, run_id: Option<&str>) -> anyhow::Result<Self> {
        let run_dir = RunDir::open_existing(dir)?;
        let config = run_dir.read_config()?;
        Self::new(run_dir, config, run_id)
    }

    /// The run in `run_dir` whose config is `config` (the one its `config.toml` holds, already
    /// in memory); `run_id` overrides the id derived from the directory.
    pub fn new(run_dir: RunDir, config: ValidConfig, run_id: Option<&str>) -> anyhow::Result<Self> {
        let run = match run_id {
            Some(id) => RunId::new(id)?,
            None => run_id_of(run_dir.path())?,
        };
        Ok(Self {
            expect: Expect {
                config_hash: config.config_hash(),
                layout_hash: config.network().layout_hash(),
                n_params: config.network().n_params(),
            },
            run_dir,
            config,
            run,
        })
    }

    /// What a rollout reader of this run accepts: this run's hash, actors, envs and records,
    /// and rollouts of at most `max_records` records.
    pub fn rollout_limits(&self, max_records: usize) -> ipc::rollouts::RolloutLimits {
        ipc::rollouts::RolloutLimits {
            config_hash: self.expect.config_hash,
            n_actors: self.config.actors as u32,
            n_envs: self.config.envs_per_actor as u32,
            shape: self.record_shape(),
            max_records,
        }
    }

    /// The run's records (its env's observation and action).
    pub fn record_shape(&self) -> ipc::record::RecordShape {
        crate::wire::record_shape(&self.config)
    }

    /// The most records a rollout of this run's actors holds (A3C's actors send none).
    pub fn rollout_records(&self) -> usize {
        rl::pacing::max_rollout_records(&self.config)
    }

    /// The inbox an actor's rollouts wake: the replay server's for the DQN family, else the
    /// learner's.
    pub fn rollout_inbox(&self) -> ipc::names::InboxName {
        match self.config.algo.family() {
            rl::Family::Replay => ipc::names::InboxName::ReplayServer,
            _ => ipc::names::InboxName::Learner,
        }
    }

    /// What an episodes reader of this run accepts.
    pub fn episode_limits(&self) -> ipc::episodes::EpisodeLimits {
        ipc::episodes::EpisodeLimits {
            config_hash: self.expect.config_hash,
            n_actors: self.config.actors as u32,
            n_envs: self.config.envs_per_actor as u32,
            max_length: self.config.env.max_episode_steps(),
        }
    }

    /// The run's name for messages: its id and directory.
    pub fn describe(&self) -> String {
        format!(
            "run {} ({})",
            self.run.as_str(),
            self.run_dir.path().display()
        )
    }
}

/// Removes what a finished run left in shared memory (dead nodes' resources and every file with
/// the run's prefix); refuses while a process of the run is alive. Returns the files removed.
pub fn clean_run(run: &RunId) -> anyhow::Result<usize> {
    Ok(ipc::cleanup::remove_run_files(run)?)
}

/// The roles of `run` whose processes are alive (the bridge's node and unnamed ones left out).
pub fn alive_roles(run: &RunId) -> anyhow::Result<Vec<Role>> {
    Ok(ipc::cleanup::nodes(run)?
        .into_iter()
        .filter(|n| n.alive)
        .filter_map(|n| n.role())
        .collect())
}

/// The roles of `run` whose processes are alive (by their iceoryx2 node names).
pub fn live_role_names(run: &RunId) -> anyhow::Result<Vec<String>> {
    Ok(ipc::cleanup::nodes(run)?
        .into_iter()
        .filter(|n| n.alive)
        .map(|n| n.name.unwrap_or_else(|| "an unnamed role".into()))
        .collect())
}

/// Makes the run's files owner-only (see `ipc::cleanup::restrict_run_files`); a role calls it once
/// its ports are open. A failure is logged, not fatal: the files stay as iceoryx2 made them.
pub fn restrict_run_files(run: &RunId) {
    match ipc::cleanup::restrict_run_files(run) {
        Ok(n) => tracing::debug!(files = n, "made the run's files owner-only"),
        Err(e) => tracing::warn!("could not restrict the run's file modes: {e:#}"),
    }
}

/// Run ids that have files left in shared memory.
pub fn runs_with_files() -> Vec<String> {
    ipc::cleanup::runs_with_files()
}

/// Files of `run` still in shared memory or iceoryx2's directories.
pub fn run_files(run: &RunId) -> anyhow::Result<Vec<std::path::PathBuf>> {
    Ok(ipc::cleanup::run_files(run)?)
}

/// How many files `run` has in shared memory and iceoryx2's directories (those inside a node
/// directory counted one by one).
pub fn run_file_count(run: &RunId) -> anyhow::Result<usize> {
    Ok(ipc::cleanup::run_file_count(run)?)
}

/// Set when a role should finish (a signal, or the launcher in thread mode).
#[derive(Debug, Clone, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// A flag not yet set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks the role to finish.
    pub fn set(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// True once asked.
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// How roles behave, beyond the run's config.
#[derive(Debug, Clone)]
pub struct RoleOptions {
    /// Actors wait for the learner after every rollout (or gradient), in turn, so the run
    /// matches `rl::local` exactly (DQN family, A3C).
    pub lockstep: bool,
    /// How long a role waits for a peer (the learner's first params, the replay server's
    /// readiness, a dead learner's return) before it gives up with an error.
    pub connect_timeout: Duration,
    /// Asks the role to finish.
    pub stop: StopFlag,
    /// When the learner ends the run before its budget (`--until-solved`, `--stop-on-eval`).
    pub ends_early: rundir::run_log::EndsEarly,
    /// The learner writes TensorBoard event files (`RUN_DIR/tb/`).
    pub tensorboard: bool,
    /// The learner writes `checkpoint.bin` every this many learner steps (and when it starts and
    /// stops), at the end of the turn that reaches them (a DQN-family turn learns from up to 16
    /// batches).
    pub checkpoint_every: u64,
    /// Processes of this actor index that ran before this one in the run (its supervisor counts
    /// them): a replacement draws fresh random streams and starts its ε clock where the run is.
    pub restart: u64,
}

/// Learner steps between two checkpoints unless `--checkpoint-every` says otherwise (about five
/// a second for the DQN family and A3C on this machine's learner speeds).
pub const CHECKPOINT_EVERY: u64 = 5000;

impl Default for RoleOptions {
    fn default() -> Self {
        Self {
            ends_early: rundir::run_log::EndsEarly::default(),
            tensorboard: true,
            lockstep: false,
            connect_timeout: Duration::from_secs(30),
            stop: StopFlag::new(),
            checkpoint_every: CHECKPOINT_EVERY,
            restart: 0,
        }
    }
}

/// How long a role blocks on its inbox before it looks around (stop flag, peers alive).
pub const POLL: Duration = Duration::from_millis(100);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_follow_the_directory() {
        let a = tempfile::tempdir().expect("tempdir");
        let b = tempfile::tempdir().expect("tempdir");
        let id_a = run_id_of(a.path()).expect("id");
        assert_eq!(id_a, run_id_of(&a.path().join(".")).expect("id"));
        assert_ne!(id_a, run_id_of(b.path()).expect("id"));
        assert!(run_id_of(&a.path().join("missing")).is_err());
    }
}
