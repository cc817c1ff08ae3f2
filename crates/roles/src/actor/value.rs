//! The DQN family's actor: ε-greedy rollouts of `dqn.rollout_len` steps per env to the replay
//! server, paced by the learner's acks ([`rl::pacing::dqn_slack_rollouts`] ahead, none in
//! lock-step).

use ipc::names::InboxName;
use ipc::rollouts::{Layout, RolloutSender};
use rl::actor::ValueActor;
use rl::pacing::{dqn_slack_rollouts, value_rollout_records};

use super::message::RolloutMessage;
use super::shell::{Latest, Shell};
use super::{FamilyActor, Pacing, Turns};

/// A DQN-family actor and its rollouts channel.
pub(super) struct ValueFamily {
    actor: ValueActor,
    out: RolloutSender,
    pacing: Pacing,
    /// Steps per env in a rollout.
    rollout_len: usize,
    layout: Layout,
}

impl ValueFamily {
    /// Opens the rollouts channel to the replay server and the actor, at the shell's params.
    pub fn open(shell: &Shell) -> anyhow::Result<Self> {
        let ctx = shell.ctx();
        let config = &ctx.config;
        let out = shell.rollout_sender(value_rollout_records(config), InboxName::ReplayServer)?;
        let latest = shell.params();
        let mut actor = ValueActor::in_life(config, shell.actor_idx(), latest.params, shell.life());
        actor.set_params(latest.params, latest.version);
        Ok(Self {
            actor,
            out,
            pacing: Pacing {
                actor_idx: shell.actor_idx(),
                n_actors: config.actors,
                slack: dqn_slack_rollouts(config, shell.lockstep()),
            },
            rollout_len: config.dqn.rollout_len,
            // n-step transitions leave late and in bursts: a rollout of them has no fixed shape.
            layout: if config.dqn.n_step > 1 {
                Layout::Transitions
            } else {
                Layout::TimeMajor
            },
        })
    }
}

impl FamilyActor for ValueFamily {
    type Message = RolloutMessage;

    fn turns(&self) -> Turns {
        Turns::Paced(self.pacing)
    }

    fn act(&mut self, seq: u64, latest: Latest, reuse: Option<RolloutMessage>) -> RolloutMessage {
        if latest.version != self.actor.params_version() {
            self.actor.set_params(latest.params, latest.version);
        }
        // The last rollout is no longer needed: a later one shows the receiver any loss.
        let mut rollout = reuse.unwrap_or_else(|| RolloutMessage {
            finished: Vec::new(),
            transitions: Vec::new(),
            seq: 0,
            params_version: 0,
            env_steps: 0,
            layout: self.layout,
        });
        rollout.transitions.clear();
        rollout.finished.clear();
        for _ in 0..self.rollout_len {
            self.actor
                .step(&mut rollout.transitions, &mut rollout.finished);
        }
        rollout.seq = seq;
        rollout.params_version = self.actor.params_version();
        rollout.env_steps = self.actor.env_steps();
        rollout
    }

    fn out(&self) -> &RolloutSender {
        &self.out
    }
}
