//! The learner's checkpoints: what a family's state adds to the run's counters, when a checkpoint
//! is due, and how a learner started on a run directory that holds one resumes that run.
//!
//! Checkpoints are written by a thread of their own ([`rundir::checkpoint::Writer`]): the learner
//! hands one over every `--checkpoint-every` learner steps, when it starts and when it stops, and
//! never waits for the disk.

use std::path::Path;

use anyhow::bail;

use crate::role::{RoleOptions, RunContext};
use rundir::checkpoint::{self, Checkpoint};
use rundir::run_log::{LogOptions, Placement, Progress, RunLog};

/// The learner's logs: evaluation in a thread of its own, off the learner's hot path.
fn log_options(opts: &RoleOptions) -> LogOptions {
    LogOptions {
        ends_early: opts.ends_early,
        placement: Placement::Thread,
        tensorboard: opts.tensorboard,
    }
}

/// The run's counters when this learner started (all zero in a new run).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Base {
    pub learner_steps: u64,
    pub env_steps: u64,
    /// Times the run had been resumed before this learner.
    pub generation: u64,
    pub rejected: u64,
    /// Actors' messages lost on their way before this learner.
    pub messages_lost: u64,
}

/// A family's state for a checkpoint.
pub(super) struct LearnerState<'s> {
    pub learner_steps: u64,
    pub env_steps: u64,
    pub params: &'s [f32],
    pub target: Option<&'s [f32]>,
    pub adam: &'s nn::Adam,
    pub rng: Option<&'s rand_pcg::Pcg64Mcg>,
    pub epsilon: Option<f64>,
    /// SAC's or TD3's learner, whose critics (and the rest: [`rl::off_policy_state::OffPolicyState`])
    /// a checkpoint copies.
    pub off_policy: Option<&'s rl::off_policy::OffPolicyLearner>,
    /// Messages the family's own channels rejected.
    pub rejected: u64,
}

/// The checkpoint writer and its schedule.
pub(super) struct Checkpointing {
    writer: Option<checkpoint::Writer>,
    /// Learner steps between two checkpoints.
    every: u64,
    /// Learner steps at the last checkpoint handed to the writer.
    at: u64,
}

impl Checkpointing {
    /// A writer to `path`, every `every` learner steps from `learner_steps` on.
    pub fn new(path: &Path, every: u64, learner_steps: u64) -> anyhow::Result<Self> {
        Ok(Self {
            writer: Some(checkpoint::Writer::new(path)?),
            every: every.max(1),
            at: learner_steps,
        })
    }

    /// True when `--checkpoint-every` learner steps have passed since the last checkpoint, at
    /// `learner_steps` now.
    pub fn due(&self, learner_steps: u64) -> bool {
        learner_steps >= self.at + self.every
    }

    /// Hands `cp` to the writer (which writes it while the learner goes on).
    pub fn offer(&mut self, cp: Checkpoint) {
        self.at = cp.learner_steps;
        if let Some(writer) = &self.writer
            && let Err(e) = writer.offer(cp)
        {
            tracing::warn!("checkpoint not written: {e:#}");
        }
    }

    /// Writes `last` and stops the writer; returns the checkpoints written in all.
    pub fn finish(&mut self, last: Checkpoint) -> anyhow::Result<Option<u64>> {
        self.writer.take().map(|w| w.finish(last)).transpose()
    }
}

/// Adam for the network of `config`, with the moments and step of `cp`.
pub(super) fn restored_adam(config: &rl::ValidConfig, cp: &Checkpoint) -> nn::Adam {
    let mut adam = rl::init::make_adam(config);
    adam.first_moment.copy_from_slice(&cp.adam_first_moment);
    adam.second_moment.copy_from_slice(&cp.adam_second_moment);
    adam.t = cp.adam_t;
    adam
}

/// Opens the run's logs: a new run's, or, when the run directory holds a `checkpoint.bin`, those
/// of the run it resumes (after checking that the checkpoint is this run's and the run is not
/// complete).
pub(super) fn open_logs<'p>(
    ctx: &RunContext,
    opts: &RoleOptions,
    progress: &'p mut dyn Progress,
) -> anyhow::Result<(RunLog<'p>, Option<Checkpoint>, Base)> {
    let config = &ctx.config;
    let run_dir = &ctx.run_dir;
    let path = run_dir.checkpoint_path();
    if !path.exists() {
        let logged = rundir::run_log::read_episodes(&run_dir.episodes_path())?.len();
        if logged > 0 {
            bail!(
                "{} already holds {logged} episodes but no checkpoint.bin to resume from; start the run in a new --run-dir",
                run_dir.path().display()
            );
        }
        let log = RunLog::open(config, run_dir, log_options(opts), progress)?;
        return Ok((log, None, Base::default()));
    }
    if let Ok(summary) = run_dir.read_summary()
        && rundir::run_log::is_complete(&summary, config)
    {
        bail!(
            "the run in {} is complete ({} episodes; see summary.json): nothing to resume",
            run_dir.path().display(),
            summary.episodes
        );
    }
    let cp = checkpoint::read_for(&path, config)?;
    let (log, last) = RunLog::resume(
        config,
        run_dir,
        log_options(opts),
        progress,
        cp.wall_s,
        cp.policy_lag,
    )?;
    let base = Base {
        learner_steps: cp.learner_steps,
        env_steps: cp
            .env_steps
            .max(last.as_ref().map_or(0, |e| e.record.env_steps)),
        generation: cp.resumes + 1,
        rejected: cp.rejected_messages,
        messages_lost: cp.messages_lost,
    };
    tracing::info!(
        learner_steps = base.learner_steps,
        env_steps = base.env_steps,
        episodes = log.episodes(),
        checkpoint_episodes = cp.episodes,
        resumes = base.generation,
        "resuming the run from its checkpoint"
    );
    Ok((log, Some(cp), base))
}
