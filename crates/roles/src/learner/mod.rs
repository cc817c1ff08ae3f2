//! The learner role: owns the params, learns from what the actors send, publishes params back,
//! and writes the run's logs (`episodes.jsonl`, `learner.jsonl`, `summary.json`, `snapshot.bin`)
//! in the same format as the local backend.
//!
//! This file is the map: open the hub (ports and logs, resuming a run that has a checkpoint),
//! run the family's loop, tell every role to stop, write the final checkpoint and the summary.
//! Each concern has a file of its own:
//!
//! - [`hub`]: the ports, publishing, waiting, the stop, the logs;
//! - [`ledger`]: the episodes the actors reported, released in order for logging;
//! - [`checkpointing`]: checkpoints while the run goes on, and resuming from one;
//! - [`replay_feed`]: batches from the replay server (pipelining, liveness, server epochs);
//! - [`value`], [`a3c`], [`barrier`]: one loop per family of ARCHITECTURE §3 — the DQN family's TD
//!   steps on sampled batches, A3C's gradients applied as they arrive, and the A2C / REINFORCE
//!   barrier.
//!
//! The run ends at the episode budget (or on a stop request): the learner tells every role to
//! stop, then evaluates and writes the summary.

mod a3c;
mod barrier;
mod checkpointing;
mod hub;
mod impala;
mod ledger;
mod replay_feed;
mod value;

use anyhow::Context;
use rl::Family;

use crate::checkpoint::Checkpoint;
use crate::role::{RoleOptions, RunContext};
use runfiles::Summary;

use crate::run_log::{Ending, Progress};
use hub::Hub;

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
    /// What a loop that ends in `state` hands back.
    fn at(hub: &Hub, state: &checkpointing::LearnerState) -> Self {
        Self {
            params: state.params.to_vec(),
            env_steps: state.env_steps,
            learner_steps: state.learner_steps,
            rejected: state.rejected,
            checkpoint: hub.checkpoint_of(state),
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
    let mut hub = Hub::new(ctx, opts, progress).context("opening the learner's ports")?;
    tracing::info!(
        run = ctx.run.as_str(),
        algo = ctx.config.algo.name(),
        actors = ctx.config.actors,
        "learner started"
    );
    let trained = match ctx.config.algo.family() {
        Family::Replay => value::train(&mut hub),
        Family::Gradients => a3c::train(&mut hub),
        Family::Barrier => barrier::train(&mut hub),
        Family::Trajectories => impala::train(&mut hub),
    };
    // Every role stops, whatever happened here.
    let version = trained.as_ref().map_or(0, |t| t.learner_steps);
    if let Err(e) = hub.stop_others(version) {
        tracing::warn!("could not tell the other roles to stop: {e:#}");
    }
    let trained = trained?;
    if let Some(written) = hub
        .checkpoints
        .finish(trained.checkpoint)
        .context("writing the learner's checkpoint")?
    {
        tracing::info!(checkpoints = written, "final checkpoint written");
    }
    if let Some(e) = hub.write_error.take() {
        return Err(e.context("writing the run's logs"));
    }
    let stopped_early = !hub.log.full();
    let rejected = hub.rejected() + trained.rejected;
    tracing::info!(
        episodes = hub.log.episodes(),
        learner_steps = trained.learner_steps,
        rejected,
        "learner finished training; evaluating"
    );
    let ending = Ending {
        params: trained.params,
        env_steps: trained.env_steps,
        learner_steps: trained.learner_steps,
        stopped_early,
        backend: "distributed",
        rejected_messages: rejected,
        actor_restarts: hub.actor_restarts(),
        replay_server_restarts: hub.replay_server_restarts,
        messages_lost: hub.messages_lost(),
        resumes: hub.base.generation,
    };
    hub.log.finish(&ctx.config, &ctx.run_dir, ending)
}
