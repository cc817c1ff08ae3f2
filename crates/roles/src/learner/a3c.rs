//! A3C's learner: applies each actor's gradient as it arrives (asynchronous); params go out after
//! every turn that applied one, and a gradient's episodes are logged once it is applied, as
//! `rl::local` logs them. A copy of a gradient it applied (sent again when its ack stalled) is
//! dropped; one that never came (a number its actor skipped) is counted as consumed in the ack.

use ipc::gradients::{self, GradientReceiver};
use rl::pacing::{Arrival, Arrivals};
use rl::record::{LearnerRecord, PG_LOG_EVERY};

use super::checkpointing::LearnerState;
use super::driver::{EpisodeRelease, FamilyLearner, Taken, Turn};
use super::pg_state::PgState;
use super::shell::Shell;

/// A3C's learner and its gradients channel.
pub(super) struct A3cLearner {
    state: PgState,
    gradients_in: GradientReceiver,
    seen: Arrivals,
    /// The largest policy lag since the last learner record.
    lag_max: u64,
}

impl A3cLearner {
    /// Opens the gradients channel and the learner, resumed from the shell's checkpoint if it has
    /// one.
    pub fn open(shell: &mut Shell) -> anyhow::Result<Self> {
        let ctx = shell.ctx();
        let gradients_in =
            gradients::receiver(shell.node(), &ctx.run, ctx.expect, ctx.config.actors)?;
        let (state, _) = PgState::open(shell);
        Ok(Self {
            state,
            gradients_in,
            seen: Arrivals::new(ctx.config.actors),
            lag_max: 0,
        })
    }
}

impl FamilyLearner for A3cLearner {
    const RELEASE: EpisodeRelease = EpisodeRelease::WithTheirMessage;

    fn turn(&mut self, turn: &mut Turn) -> anyhow::Result<()> {
        let Self {
            state,
            seen,
            lag_max,
            ..
        } = self;
        let drained = self.gradients_in.drain(|h, grads, ()| {
            if seen.take(h.actor_idx as usize, h.incarnation, h.seq) == Arrival::Copy {
                return;
            }
            let lag = state.version.saturating_sub(h.params_version);
            *lag_max = (*lag_max).max(lag);
            state.adam.step(&mut state.params, grads);
            state.version += 1;
            state.env_steps += u64::from(h.n_transitions);
            turn.taken.push(Taken {
                actor: h.actor_idx as usize,
                seq: h.seq,
                env_steps: state.env_steps,
            });
            if state.version.is_multiple_of(PG_LOG_EVERY) {
                turn.records.push(LearnerRecord {
                    learner_steps: state.version,
                    env_steps: state.env_steps,
                    loss: h.policy_loss,
                    value_loss: h.value_loss,
                    entropy: h.entropy,
                    policy_lag: lag as f64,
                    policy_lag_max: Some(std::mem::take(lag_max) as f64),
                    ..LearnerRecord::default()
                });
            }
        })?;
        turn.heard = drained > 0;
        turn.wait = drained == 0;
        if !turn.taken.is_empty() {
            // Every gradient applied, and every one lost on its way, is consumed: that is the
            // actors' ack.
            let lost = self.seen.skipped();
            turn.lost = Some(lost);
            turn.publish = Some(self.state.version - self.state.base_steps + lost);
        }
        Ok(())
    }

    fn rejected(&self) -> u64 {
        self.gradients_in.rejected().total()
    }

    fn state(&self) -> LearnerState<'_> {
        self.state.checkpoint(None, self.rejected())
    }
}
