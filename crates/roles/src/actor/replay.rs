//! The replay family's actor (the DQN family's ε-greedy one, SAC's and TD3's continuous one):
//! rollouts of `rollout_len` steps per env to the replay server (SAC and TD3: one step), paced by
//! the learner's acks ([`rl::pacing::replay_slack_rollouts`] ahead, none in lock-step).

use ipc::names::InboxName;
use ipc::rollouts::{Layout, RolloutSender};
use rl::actor::Actor;
use rl::pacing::{replay_rollout_records, replay_slack_rollouts};

use super::message::RolloutMessage;
use super::shell::{Latest, Shell};
use super::{FamilyActor, Pacing, Turns};
use crate::wire::WireAction;

/// A replay actor and its rollouts channel.
pub(super) struct ReplayFamily<R: Actor> {
    actor: R,
    out: RolloutSender,
    pacing: Pacing,
    /// Steps per env in a rollout.
    rollout_len: usize,
    layout: Layout,
}

impl<R: Actor> ReplayFamily<R> {
    /// Opens the rollouts channel to the replay server and the actor, at the shell's params.
    pub fn open(shell: &Shell) -> anyhow::Result<Self> {
        let ctx = shell.ctx();
        let config = &ctx.config;
        let replay = config.replay();
        let out = shell.rollout_sender(replay_rollout_records(config), InboxName::ReplayServer)?;
        let latest = shell.params();
        let mut actor = R::in_life(config, shell.actor_idx(), latest.params, shell.life());
        actor.set_params(latest.params, latest.version);
        Ok(Self {
            actor,
            out,
            pacing: Pacing {
                actor_idx: shell.actor_idx(),
                n_actors: config.actors,
                slack: replay_slack_rollouts(config, shell.lockstep()),
            },
            rollout_len: replay.rollout_len,
            // n-step transitions leave late and in bursts: a rollout of them has no fixed shape.
            layout: if replay.n_step > 1 {
                Layout::Transitions
            } else {
                Layout::TimeMajor
            },
        })
    }
}

impl<R: Actor<Action: WireAction>> FamilyActor for ReplayFamily<R> {
    type Message = RolloutMessage<R::Action>;

    fn turns(&self) -> Turns {
        Turns::Paced(self.pacing)
    }

    fn act(
        &mut self,
        seq: u64,
        latest: Latest,
        reuse: Option<RolloutMessage<R::Action>>,
    ) -> RolloutMessage<R::Action> {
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
