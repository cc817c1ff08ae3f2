//! IMPALA's actor: trajectories of `pg.rollout_len` steps per env, each acted on with the latest
//! params it has and carrying the behaviour policy's log-probabilities, to the learner; paced as
//! A3C's gradients.

use ipc::names::InboxName;
use ipc::rollouts::{Layout, RolloutSender};
use rl::actor::PolicyActor;
use rl::collect::collect_rollout;
use rl::pacing::async_slack_rounds;

use super::message::RolloutMessage;
use super::shell::{Latest, Shell};
use super::{FamilyActor, Pacing, Turns};

/// An IMPALA actor and its trajectories channel.
pub(super) struct ImpalaFamily {
    actor_idx: usize,
    actor: PolicyActor,
    out: RolloutSender,
    pacing: Pacing,
    /// Steps per env in a trajectory.
    rollout_len: usize,
}

impl ImpalaFamily {
    /// Opens the trajectories channel and the actor, at the shell's params.
    pub fn open(shell: &Shell) -> anyhow::Result<Self> {
        let ctx = shell.ctx();
        let config = &ctx.config;
        let out = shell.rollout_sender(ctx.rollout_records(), InboxName::Learner)?;
        let latest = shell.params();
        Ok(Self {
            actor_idx: shell.actor_idx(),
            actor: PolicyActor::in_life(config, shell.actor_idx(), latest.params, shell.life()),
            out,
            pacing: Pacing {
                actor_idx: shell.actor_idx(),
                n_actors: config.actors,
                slack: async_slack_rounds(shell.lockstep()),
            },
            rollout_len: config.pg.rollout_len,
        })
    }
}

impl FamilyActor for ImpalaFamily {
    type Message = RolloutMessage;

    fn turns(&self) -> Turns {
        Turns::Paced(self.pacing)
    }

    fn act(&mut self, seq: u64, latest: Latest, reuse: Option<RolloutMessage>) -> RolloutMessage {
        // As in rl::local: the latest params before every trajectory.
        if latest.version != self.actor.params_version() {
            self.actor.set_params(latest.params, latest.version);
        }
        let mut finished = reuse.map(|m| m.finished).unwrap_or_default();
        finished.clear();
        let trajectory = collect_rollout(
            &mut self.actor,
            self.actor_idx,
            self.rollout_len,
            &mut finished,
        );
        RolloutMessage {
            finished,
            transitions: trajectory.transitions,
            seq,
            params_version: trajectory.params_version,
            env_steps: self.actor.env_steps(),
            layout: Layout::TimeMajor,
        }
    }

    fn out(&self) -> &RolloutSender {
        &self.out
    }
}
