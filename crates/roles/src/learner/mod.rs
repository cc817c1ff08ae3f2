//! The learner role: owns the params, learns from what the actors send, publishes params back,
//! and writes the run's logs (`episodes.jsonl`, `learner.jsonl`, `summary.json`, `snapshot.bin`)
//! in the same format as the local backend.
//!
//! This file is the map: open the shell (ports and logs, resuming a run that has a checkpoint),
//! open the family's learner, drive it, tell every role to stop, write the final checkpoint and
//! the summary. Each concern has a file of its own:
//!
//! - [`driver`]: the one loop, and the trait ([`driver::FamilyLearner`]) a family implements;
//! - [`shell`]: the ports, publishing, waiting, the stop, the logs, checkpoints handed over;
//! - [`ledger`]: the episodes the actors reported, released in order for logging;
//! - [`checkpointing`]: the checkpoint schedule, and resuming from a checkpoint;
//! - [`replay_feed`]: batches from the replay server (pipelining, liveness, replacement servers);
//! - [`replay`], [`a3c`], [`barrier`], [`impala`]: one [`driver::FamilyLearner`] per family of
//!   ARCHITECTURE §3 — the DQN family's TD steps on sampled batches, A3C's gradients applied as
//!   they arrive, the A2C / REINFORCE / PPO barrier, and IMPALA's V-trace steps on trajectories
//!   taken as they arrive.
//!
//! The run ends at the episode budget (or on a stop request): the learner tells every role to
//! stop, then evaluates and writes the summary.

mod a3c;
mod barrier;
mod checkpointing;
mod driver;
mod impala;
mod ledger;
mod pg_state;
mod replay;
mod replay_feed;
mod shell;

use anyhow::Context;
use rl::Family;

use crate::role::{RoleOptions, RunContext};
use rundir::checkpoint::Checkpoint;
use runfiles::Summary;

use driver::drive;
use rundir::run_log::Progress;
use shell::Shell;

/// What a family's loop ends with.
struct Trained {
    params: Vec<f32>,
    env_steps: u64,
    learner_steps: u64,
    /// Messages the family's own channels rejected.
    rejected: u64,
    /// The learner's state at the end.
    checkpoint: Checkpoint,
}

impl Trained {
    /// What a learner that ends in `state` hands back.
    fn at(shell: &Shell, state: &checkpointing::LearnerState) -> Self {
        Self {
            params: state.params.to_vec(),
            env_steps: state.env_steps,
            learner_steps: state.learner_steps,
            rejected: state.rejected,
            checkpoint: shell.checkpoint_of(state),
        }
    }
}

/// Runs the learner of the run to its episode budget (or a stop) and writes its summary. As the
/// run's owner it is the last role to leave; then it removes the run's files from shared memory
/// (unless another process of the run is still alive, e.g. the launcher's other threads, which
/// then clean up themselves).
pub fn run(
    ctx: &RunContext,
    opts: &RoleOptions,
    progress: &mut dyn Progress,
) -> anyhow::Result<Summary> {
    let summary = learn(ctx, opts, progress);
    if let Err(e) = crate::role::clean_run(&ctx.run) {
        tracing::debug!("run files left for the launcher: {e:#}");
    }
    summary
}

fn learn(
    ctx: &RunContext,
    opts: &RoleOptions,
    progress: &mut dyn Progress,
) -> anyhow::Result<Summary> {
    let mut shell = Shell::new(ctx, opts, progress).context("opening the learner's ports")?;
    tracing::info!(
        run = ctx.run.as_str(),
        algo = ctx.config.algo.name(),
        actors = ctx.config.actors,
        "learner started"
    );
    let trained = match ctx.config.algo.family() {
        // SAC's and TD3's actor-critic on a box env.
        Family::Replay if matches!(ctx.config.env.action_space(), envs::ActionSpace::Box(_)) => {
            replay::ReplayLearner::<rl::off_policy::OffPolicyLearner>::open(&mut shell)
                .and_then(|mut f| drive(&mut shell, &mut f))
        }
        Family::Replay => replay::ReplayLearner::<replay::Dqn>::open(&mut shell)
            .and_then(|mut f| drive(&mut shell, &mut f)),
        Family::Gradients => {
            a3c::A3cLearner::open(&mut shell).and_then(|mut f| drive(&mut shell, &mut f))
        }
        // A2C's and PPO's Gaussian policy on a box env.
        Family::Barrier if matches!(ctx.config.env.action_space(), envs::ActionSpace::Box(_)) => {
            barrier::BarrierLearner::<envs::Continuous>::open(&mut shell)
                .and_then(|mut f| drive(&mut shell, &mut f))
        }
        Family::Barrier => barrier::BarrierLearner::<u8>::open(&mut shell)
            .and_then(|mut f| drive(&mut shell, &mut f)),
        Family::Trajectories => {
            impala::ImpalaLearner::open(&mut shell).and_then(|mut f| drive(&mut shell, &mut f))
        }
    };
    // Every role stops, whatever happened here.
    let version = trained.as_ref().map_or(0, |t| t.learner_steps);
    if let Err(e) = shell.stop_others(version) {
        tracing::warn!("could not tell the other roles to stop: {e:#}");
    }
    shell.finish(trained?)
}
